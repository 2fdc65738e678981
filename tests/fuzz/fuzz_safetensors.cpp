// CNN weights (--weights FILE.safetensors).
#include "fuzz_input.hpp"
#include "scoring/cnn/safetensors.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  return fuzz::feed_file(data, size, "weights.safetensors", [](const std::filesystem::path& p) { scoring::read_safetensors(p); });
}
