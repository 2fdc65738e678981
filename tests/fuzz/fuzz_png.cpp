// Image files as users bring them (PNG; the reader checks the header before decoding).
#include "engine/dataset/image.hpp"
#include "fuzz_input.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  return fuzz::feed_file(data, size, "image.png", [](const std::filesystem::path& p) { read_image(p); });
}
