#pragma once
// 3DGS training on the device: render -> loss -> backward -> Adam, with adaptive
// density control, the SH degree schedule, checkpoints, a stop flag and NaN detection.
// Hyper-parameters default to the 3DGS paper's (Kerbl et al. 2023)
// with the SplatPose+ schedule (15 000 iterations, densify every 1000).
//
// Repeatability: the view order and the split samples are functions of `seed` and the
// iteration alone, so a run and a resumed run draw the same. The backward pass sums
// per-pixel gradient contributions with float atomics, whose order varies from run to run;
// two runs with one seed on one device therefore agree to float rounding at first and
// drift apart slowly (and a densification threshold decision can flip). Without atomic
// accumulation differences (e.g. a single-threaded driver) a run is bit-repeatable.
#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/image.hpp"
#include "engine/vk/commands.hpp"
#include "engine/splat/model.hpp"

namespace splatpose::train {

struct TrainingView {
  std::string name;
  Image rgb;  // 3 channels, the camera's size, composited on white
  Intrinsics camera;
  Pose cam_from_world;
};

struct Progress;

struct TrainOptions {
  int iterations = 15000;
  int densify_from = 500;  // densify at iterations > densify_from that are multiples of the interval
  int densify_until = 15000;
  int densify_interval = 1000;
  int opacity_reset_interval = 3000;
  int sh_interval = 1000;
  int max_sh_degree = 3;
  float grad_threshold = 2e-4f;
  // Densify by the sum of per-pixel |dL/d mean2d| (AbsGS) rather than |sum of per-pixel
  // dL/d mean2d| (3DGS); grad_threshold then applies to that sum.
  bool absolute_gradient = false;
  float percent_dense = 0.01f;
  float prune_opacity = 0.005f;
  float lambda_dssim = 0.2f;
  std::uint64_t seed = 0;
  int checkpoint_every = 0;  // 0: only on stop
  std::filesystem::path checkpoint_dir;  // empty: no checkpoints
  bool resume = false;                   // continue from checkpoint_dir/checkpoint.json
  std::size_t max_gaussians = 2000000;   // hard cap for densification (device memory, 128 MiB bindings)
  std::atomic<bool>* stop = nullptr;     // set (e.g. by SIGINT): checkpoint and return interrupted
  std::function<void(const Progress&)> on_progress;
  int progress_every = 50;

  // Learning rates (3DGS); the position rate decays exponentially from position_lr to
  // position_lr_final over position_lr_steps (0: the whole run), both times the extent.
  float position_lr = 1.6e-4f, position_lr_final = 1.6e-6f;
  int position_lr_steps = 0;
  float sh_dc_lr = 2.5e-3f, sh_rest_lr = 2.5e-3f / 20, opacity_lr = 0.05f, scaling_lr = 5e-3f, rotation_lr = 1e-3f;
  float extent = 0;  // scene extent; 0: scene_extent(views)
};

struct Progress {
  int iteration, iterations;
  double loss, psnr;  // means over the iterations since the last report
  std::size_t gaussians;
  double its_per_s, eta_s;
};

struct TrainResult {
  splat::GaussianModel model;
  int iterations_done = 0;
  bool interrupted = false;
  double seconds = 0;
  double final_loss = 0, final_psnr = 0;  // of the last iteration's view
  // Mean GPU ms per iteration: forward, loss, backward, densification statistics,
  // optimiser, densification (amortised over the iterations run).
  std::vector<gpu::StageTime> stage_ms_per_iteration;
};

// Throws Error for bad options or views (empty, sizes that disagree with the camera), for
// a missing or unreadable checkpoint on resume, and for NaN/Inf in the loss or the
// parameters, naming the iteration.
TrainResult train_gaussians(const gpu::Context& ctx, const std::vector<TrainingView>& views,
                            const splat::GaussianModel& init, const TrainOptions& options);

// 3DGS create_from_pcd: a Gaussian per point, scale = sqrt of the mean squared distance
// to its 3 nearest neighbours (at least 1e-7 squared), isotropic, as a log; identity
// rotation; opacity 0.1 (as a logit); SH DC = (rgb - 0.5) / C0, rest 0; SH degree 0.
splat::GaussianModel init_from_points(const std::vector<Eigen::Vector3f>& xyz, const std::vector<Eigen::Vector3f>& rgb);
// `count` points uniform in the ball (center, radius), near-grey colours as 3DGS's random
// init (rgb = 0.5 + U[0, 1/255] C0), then init_from_points. Deterministic for a seed.
splat::GaussianModel init_random(const Eigen::Vector3f& center, float radius, std::size_t count, std::uint64_t seed);
// 3DGS getNerfppNorm: 1.1 x the largest camera distance from the cameras' mean centre
// (1 when that is zero, e.g. a single view).
float scene_extent(const std::vector<TrainingView>& views);
// round(fraction * count) indices (at least 1) of 0..count-1, a seeded random subset,
// sorted. Throws Error unless 0 < fraction <= 1 and count >= 1.
std::vector<int> choose_reference_subset(int count, double fraction, std::uint64_t seed);

}  // namespace splatpose::train
