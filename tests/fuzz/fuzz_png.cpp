// Image files as users bring them (PNG; the reader checks the header before decoding).
#include "engine/dataset/image.hpp"
#include "fuzz_input.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  const auto path = fuzz::scratch() / "image.png";
  fuzz::write_bytes(path, {reinterpret_cast<const char*>(data), size});
  fuzz::expect_error_or_success([&] { read_image(path); });
  return 0;
}
