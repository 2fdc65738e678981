#pragma once
// train: SfM from the known reference poses (sfm/), then 3DGS initialised from its points
// (train/), then the detection threshold from held-out good views. Writes MODEL/ (see
// model_dir.hpp); model.json last.
#include <atomic>
#include <filesystem>
#include <functional>
#include <optional>

#include "engine/vk/context.hpp"
#include "cli/pipeline/model_dir.hpp"
#include "sfm/reference_model.hpp"
#include "engine/train/trainer.hpp"

namespace splatpose::pipeline {

struct TrainModelOptions {
  std::filesystem::path data, out;
  std::optional<int> size;             // 3DGS image size, longer side in px (default: the files'); SfM uses the files
  std::optional<int> max_size;         // without `size`: files larger than this train at it (a preset's cap)
  double ref_fraction = 1.0;           // seeded random subset of the references (sparse-view study)
  std::string init = "sfm";            // "sfm" points (random when too few), or "random" in the part's bound
  bool resume = false;                 // reuse OUT/sparse and continue from OUT/checkpoint
  double threshold_margin = 1.25;      // threshold = margin x highest held-out good score
  sfm::SfmOptions sfm;
  train::TrainOptions train;           // iterations, seed, checkpoints, stop flag, progress
  std::filesystem::path weights;       // CNN weights for the threshold calibration
  std::string backbone = "mobilenet_v2";  // or "efficientnet_b4"; detect scores with the same
};

struct TrainModelResult {
  ModelInfo info;
  sfm::SfmReport sfm;
  train::TrainResult train;
  bool interrupted = false;
};

TrainModelResult train_model(const gpu::Context& ctx, const TrainModelOptions& options);

}  // namespace splatpose::pipeline
