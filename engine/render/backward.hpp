#pragma once
// Gradients of the device renderer (3DGS backward): compositing back to front per pixel,
// then projection + SH per Gaussian, for the last Renderer::forward()
// (render/renderer.hpp).
#include <array>
#include <optional>

#include "engine/render/device_model.hpp"
#include "engine/render/renderer.hpp"
#include "engine/vk/buffer.hpp"
#include "engine/vk/commands.hpp"
#include "engine/vk/device_info.hpp"
#include "engine/vk/kernel.hpp"

namespace splatpose::render {

// Device gradient buffers, one per DeviceModel attribute with the model's layout (SH rest
// split by channel, 15 floats per Gaussian each; coefficients above the active degree get
// 0), plus the screen-space mean gradient for densification.
class Gradients {
 public:
  explicit Gradients(const gpu::Context& ctx);

  const gpu::Buffer& buffer(DeviceModel::Attribute a) const { return *current_[a]; }
  // 2 floats per Gaussian: dL/d(mean2d in NDC) of the last backward, i.e. dL/d(pixel x, y)
  // times (W/2, H/2), the unit the 3DGS densification threshold (2e-4) is stated in.
  // 0 for Gaussians that were not drawn.
  const gpu::Buffer& mean2d() const { return *mean2d_; }
  // 2 floats per Gaussian, same unit: the sum over pixels of each pixel's |dL/d mean2d|,
  // componentwise (AbsGS). 0 for Gaussians that were not drawn.
  const gpu::Buffer& mean2d_abs() const { return *mean2d_abs_; }
  std::size_t size() const { return count_; }
  void resize(std::size_t gaussians);  // contents undefined after a grow

 private:
  std::size_t count_ = 0;
  std::vector<gpu::ScratchBuffer> storage_;  // kAttributes + 2 (mean2d, mean2d_abs)
  std::array<const gpu::Buffer*, DeviceModel::kAttributes> current_{};
  const gpu::Buffer* mean2d_ = nullptr;
  const gpu::Buffer* mean2d_abs_ = nullptr;
};

// Whether the device can run the backward compositors' subgroup reduction (the _reduce
// kernels use subgroup vote and arithmetic).
inline bool supports_subgroup_reduce(const gpu::DeviceInfo& info) {
  return info.subgroup_vote && info.subgroup_arithmetic;
}

struct BackwardOptions {
  // Per-Gaussian accumulation across pixels: float atomic add where the probe reports
  // shaderBufferFloat32AtomicAdd, else a compare-and-swap loop on the float's bits.
  // true forces the CAS path (tests run it on devices that have float atomics).
  std::optional<bool> force_cas;
  // Sum each Gaussian's per-pixel terms over the subgroup before the atomics (needs
  // supports_subgroup_reduce(); default: where it holds). false: one atomic per pixel.
  std::optional<bool> subgroup_reduce;
  // true: each invocation walks a column of kDirectRows pixels (push_blocks.hpp), so a
  // Gaussian is loaded, reduced and accumulated once for all of them; false: one pixel per
  // invocation. Default: true on CPU drivers, where that per-Gaussian work dominates.
  std::optional<bool> direct;
};

class Backward {
 public:
  explicit Backward(const gpu::Context& ctx);

  // Records the backward pass of `renderer`'s last forward() into `cmd` (the caller
  // submits). grad_color = dL/d(renderer.color_buffer()), same layout. `grads` is resized
  // to model.size() and fully overwritten. `model` must be the one the forward rendered,
  // unchanged, and the renderer must not render again before `cmd` has run.
  // Stages (GPU timestamps): "backward composite", "backward project".
  void record(gpu::Commands& cmd, const Renderer& renderer, const DeviceModel& model, const gpu::Buffer& grad_color,
              Gradients& grads, const BackwardOptions& options = {});

 private:
  const gpu::Context* ctx_;
  // Built on first use: the compositor by accumulation (float atomics only where the
  // device has them: the capability must not even appear in a module otherwise),
  // subgroup reduction and texel reads; the projection with and without texel reads.
  gpu::KernelCache kernels_;
  gpu::ScratchBuffer grad_projected_;  // per Gaussian: dL/d(mean2d, conic, opacity, colour)
};

}  // namespace splatpose::render
