// transforms.json: the NeRF-synthetic camera file every object and render starts from.
#include "engine/dataset/transforms.hpp"
#include "fuzz_input.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  return fuzz::feed_file(data, size, "transforms.json", [](const std::filesystem::path& p) { read_transforms(p); });
}
