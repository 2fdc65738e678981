// Standard 3DGS .ply models (render --model FILE.ply, checkpoints).
#include "engine/splat/ply.hpp"
#include "fuzz_input.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  const auto path = fuzz::scratch() / "model.ply";
  fuzz::write_bytes(path, {reinterpret_cast<const char*>(data), size});
  fuzz::expect_error_or_success([&] { splat::read_ply(path); });
  return 0;
}
