#pragma once
// Training checkpoints: DIR/checkpoint.json names a model .ply and an optimiser-state file
// of the same iteration. Both are written (atomically) before the JSON is replaced
// (atomically), so the JSON always points at a complete pair; older pairs are removed.
#include <array>
#include <cstdint>
#include <filesystem>
#include <vector>

#include "engine/splat/model.hpp"
#include "engine/train/gaussians.hpp"

namespace splatpose::train {

struct Checkpoint {
  int iteration = 0;
  std::uint64_t seed = 0;
  std::array<int, kAttributes> adam_steps{};
  splat::GaussianModel model;  // sh_degree = the active degree
  std::vector<float> state;    // DeviceGaussians::download_state()
};

void write_checkpoint(const std::filesystem::path& dir, const Checkpoint& checkpoint);
// Throws Error("<file>: <problem>") for a missing, malformed or inconsistent checkpoint.
Checkpoint read_checkpoint(const std::filesystem::path& dir);

}  // namespace splatpose::train
