// A training checkpoint as --resume reads it: checkpoint.json naming model-0.ply (a fixed
// valid model) and state-0.bin, whose bytes follow the JSON after "\n--8<--\n".
#include "engine/splat/ply.hpp"
#include "engine/train/checkpoint.hpp"
#include "fuzz_input.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  const auto [json, state] = fuzz::split_two({reinterpret_cast<const char*>(data), size});
  const auto dir = fuzz::scratch() / "checkpoint";
  static const bool model_written = [&] {
    std::filesystem::create_directories(dir);
    splat::GaussianModel m;
    m.resize(2);
    m.rotations[0] = m.rotations[4] = 1;
    splat::write_ply(dir / "model-0.ply", m);
    return true;
  }();
  (void)model_written;
  fuzz::write_bytes(dir / "checkpoint.json", json);
  fuzz::write_bytes(dir / "state-0.bin", state);
  fuzz::expect_error_or_success([&] { train::read_checkpoint(dir); });
  return 0;
}
