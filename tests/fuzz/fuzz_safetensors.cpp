// CNN weights (--weights FILE.safetensors).
#include "fuzz_input.hpp"
#include "scoring/cnn/safetensors.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  const auto path = fuzz::scratch() / "weights.safetensors";
  fuzz::write_bytes(path, {reinterpret_cast<const char*>(data), size});
  fuzz::expect_error_or_success([&] { scoring::read_safetensors(path); });
  return 0;
}
