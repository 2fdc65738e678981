#pragma once
// The device Gaussian-splatting forward renderer: project -> scan tile counts -> emit
// (tile, depth) keys -> radix sort -> tile ranges -> composite per 16x16 tile.
// Conventions are those of splat/reference_rasterizer.hpp, which the tests compare with.
#include <Eigen/Core>
#include <optional>

#include "dataset/camera.hpp"
#include "dataset/image.hpp"
#include "engine/commands.hpp"
#include "primitives/radix_sort.hpp"
#include "render/device_model.hpp"

namespace splatpose::render {

struct RenderOptions {
  Eigen::Vector3f background{1, 1, 1};
  float near = 0.2f;
};

struct RenderedImage {
  Image rgb;    // 3 channels, background composited
  Image alpha;  // 1 - final transmittance
  Image depth;  // alpha-weighted view-space depth
};

struct FrameStats {
  std::size_t gaussians = 0, intersections = 0;
  std::vector<gpu::StageTime> stages;  // GPU time per pass, ms
};

class Renderer {
 public:
  // The compositing variant follows the device: shared-memory staging on GPUs, direct
  // reads on CPU drivers (see shaders/render/composite.comp); `staged` overrides.
  explicit Renderer(const gpu::Context& ctx, std::optional<bool> staged = std::nullopt);
  bool staged() const { return staged_; }

  RenderedImage render(const DeviceModel& model, const Intrinsics& camera, const Pose& cam_from_world,
                       const RenderOptions& options = {});
  const FrameStats& last_stats() const { return stats_; }

  // Device scratch memory, for the memory report: per Gaussian (projection, tile counts,
  // offsets) and per tile intersection (keys, values and the sort's ping-pong pairs).
  static constexpr std::size_t kScratchBytesPerGaussian = 64 + 4 + 4;
  static constexpr std::size_t kBytesPerIntersection = 8 + 4 + 2 * 12;

 private:
  const gpu::Context* ctx_;
  bool staged_;
  gpu::Kernel project_, emit_, ranges_, composite_;
  gpu::PrefixSum scan_;
  gpu::RadixSorter sort_;
  gpu::ScratchBuffer projected_, tiles_, offsets_, total_, keys_, values_, tile_ranges_;
  gpu::ScratchBuffer color_, alpha_, depth_, last_;
  gpu::Commands cmd_;  // reused every frame
  FrameStats stats_;
};

}  // namespace splatpose::render
