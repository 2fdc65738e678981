// Standard 3DGS .ply models (render --model FILE.ply, checkpoints).
#include "engine/splat/ply.hpp"
#include "fuzz_input.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  return fuzz::feed_file(data, size, "model.ply", [](const std::filesystem::path& p) { splat::read_ply(p); });
}
