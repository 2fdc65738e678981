// A COLMAP sparse model (cameras and images, binary or text) as references' poses. The
// input's first byte picks the form (even: binary, odd: text), the next four (little
// endian) how many of the rest are the cameras file; the images file is what follows.
#include <cstring>

#include "engine/dataset/colmap_model.hpp"
#include "fuzz_input.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  if (size < 5) return 0;
  const bool binary = data[0] % 2 == 0;
  std::uint32_t cameras_bytes;
  std::memcpy(&cameras_bytes, data + 1, 4);
  const std::size_t rest = size - 5, split = std::min<std::size_t>(cameras_bytes, rest);
  const std::filesystem::path dir = fuzz::scratch() / "sparse";
  std::filesystem::create_directories(dir);
  for (const char* f : {"cameras.txt", "images.txt", "cameras.bin", "images.bin"}) std::filesystem::remove(dir / f);
  const char* data_chars = reinterpret_cast<const char*>(data + 5);
  fuzz::write_bytes(dir / (binary ? "cameras.bin" : "cameras.txt"), {data_chars, split});
  fuzz::write_bytes(dir / (binary ? "images.bin" : "images.txt"), {data_chars + split, rest - split});
  fuzz::expect_error_or_success([&] { transforms_from_colmap(read_colmap_model(dir)); });
  return 0;
}
