#pragma once
// Adaptive density control on the device (3DGS densify_and_prune, reset_opacity), over
// DeviceGaussians. Only the new Gaussian count comes back to the host.
#include <cstdint>

#include "engine/dataset/camera.hpp"
#include "engine/primitives/scan.hpp"
#include "engine/train/gaussians.hpp"

namespace splatpose::train {

struct DensifySettings {
  float grad_threshold = 2e-4f;   // mean |d loss / d mean2d (NDC)| that selects a Gaussian
  float clone_max_scale = 0;      // percent_dense * extent: clone at or below, split above
  float prune_opacity = 0.005f;   // pruned below this opacity
  float big_scale = 0;            // > 0: also prune Gaussians whose largest scale exceeds it
  bool densify = true;            // false: prune only
  float split_factor = 1.6f;      // 3DGS: 0.8 * 2 children
  std::uint64_t seed = 0;         // split samples: hash of (seed, iteration, Gaussian, child)
  int iteration = 0;
  std::size_t max_gaussians = 2000000;  // a densification that would exceed it only prunes
};

struct DensifyOutcome {
  std::size_t before = 0, after = 0;
  bool capped = false;  // the cap turned it into a prune-only step
};

class DensityControl {
 public:
  explicit DensityControl(const gpu::Context& ctx);

  // Accumulates |mean2d gradient| (2 floats per Gaussian) and the view count for the
  // Gaussians the view drew: `visible` is nonzero for them (Renderer::visible_buffer()).
  void record_stats(gpu::Commands& cmd, const DeviceGaussians& model, const gpu::Buffer& visible,
                    const gpu::Buffer& mean2d_grad);
  // Clone, split and prune; submits its own work. Zeroes the statistics of every Gaussian.
  DensifyOutcome densify(DeviceGaussians& model, const DensifySettings& settings);
  // opacity = min(opacity, 0.01), opacity moments zeroed.
  void record_opacity_reset(gpu::Commands& cmd, const DeviceGaussians& model);

  // GPU ms of the last densify() (all its submissions).
  double last_gpu_ms() const { return last_ms_; }
  // For tests: per Gaussian of the last densify(), KEEP=1 | CLONE=2 | CHILDREN=4.
  const gpu::Buffer& codes() const { return *codes_; }

 private:
  std::uint32_t classify(const DeviceGaussians& model, const DensifySettings& s, bool densify);

  const gpu::Context* ctx_;
  gpu::Kernel stats_, classify_, scatter_, positions_, reset_;
  gpu::PrefixSum scan_;
  gpu::ScratchBuffer codes_store_, counts_store_, offsets_store_;
  gpu::Buffer total_;
  const gpu::Buffer* codes_ = nullptr;
  const gpu::Buffer* offsets_ = nullptr;
  gpu::Commands cmd_;
  double last_ms_ = 0;
  void submit();  // submits cmd_, adds its GPU time to last_ms_
};

// The split sample of density_split_positions.comp, mirrored in C++ for the tests:
// z ~ N(0, I) for (seed, iteration, Gaussian, child).
Eigen::Vector3f split_normal_sample(std::uint64_t seed, int iteration, std::uint32_t gaussian, std::uint32_t child);

}  // namespace splatpose::train
