// transforms.json: the NeRF-synthetic camera file every object and render starts from.
#include "engine/dataset/transforms.hpp"
#include "fuzz_input.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  const auto path = fuzz::scratch() / "transforms.json";
  fuzz::write_bytes(path, {reinterpret_cast<const char*>(data), size});
  fuzz::expect_error_or_success([&] { read_transforms(path); });
  return 0;
}
