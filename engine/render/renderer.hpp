#pragma once
// The device Gaussian-splatting forward renderer: project -> scan tile counts -> emit
// (tile, depth) keys -> radix sort -> tile ranges -> composite per 16x16 tile.
// Conventions are those of splat/reference_rasterizer.hpp, which the tests compare with.
#include <Eigen/Core>
#include <optional>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/image.hpp"
#include "engine/vk/commands.hpp"
#include "engine/primitives/radix_sort.hpp"
#include "engine/render/device_model.hpp"
#include "engine/vk/kernel.hpp"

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

// How emit_keys.comp packs (tile, depth) sort keys for a frame of `tiles` tiles: one
// word while tile_bits <= 12, the tile index above a depth code of at least 14 bits
// (the key rounded up to whole 8-bit radix passes: 400 px, 10 tile bits, 14 depth bits,
// 3 passes; 1024 px, 12 and 20, 4 passes); two words (depth float bits, tile) beyond
// that (over 4096 tiles, about 1024x1024), 6 passes.
struct TileKeys {
  std::uint32_t words = 2;       // 1 = packed
  std::uint32_t tile_shift = 0;  // packed: bits of the depth code; 0 for two words
  std::uint32_t sort_bits = 0;   // key bits the radix sort looks at
};
TileKeys tile_keys(std::uint32_t tiles);
// The packed depth code of emit_keys.comp: log2(depth) quantised to `bits` bits over
// [log2 min_depth, log2 max_depth], the range of the frame's blending depths
// (depth_range.comp); for tests.
std::uint32_t packed_depth_code(std::uint32_t bits, float depth, float min_depth, float max_depth);
// The packed key of emit_keys.comp (words == 1), for tests.
std::uint32_t packed_tile_key(const TileKeys& layout, std::uint32_t tile, float depth, float min_depth,
                              float max_depth);

struct FrameStats {
  std::size_t gaussians = 0, intersections = 0;
  std::vector<gpu::StageTime> stages;  // GPU time per pass, ms
};

struct RendererOptions {
  // Compositing: shared-memory staging on GPUs (shaders/render/composite.comp), direct
  // reads, several pixels per invocation, on CPU drivers (composite_direct.comp).
  // Default: by the device.
  std::optional<bool> staged;
  // The projection kernels, forward and backward, read the model through texel views
  // (their TEXEL_READS variants) while the views fit maxTexelBufferElements. Default: on
  // CPU drivers.
  std::optional<bool> texel_reads;
};

// What the last Renderer::forward() left on the device for the backward pass
// (render/backward.hpp): its sizes, view and intermediate buffers.
struct ForwardFrame {
  bool valid = false;
  std::size_t gaussians = 0;
  std::uint32_t width = 0, height = 0, grid_x = 0, grid_y = 0, intersections = 0;
  Intrinsics camera;
  Pose pose;
  RenderOptions options;
  const gpu::Buffer *projected = nullptr, *values = nullptr, *ranges = nullptr, *last = nullptr,
                    *final_T = nullptr, *color = nullptr, *alpha = nullptr, *depth = nullptr, *tiles = nullptr,
                    *visible = nullptr;
};

class Renderer {
 public:
  explicit Renderer(const gpu::Context& ctx, const RendererOptions& options = {});
  bool staged() const { return staged_; }
  // Whether the projection of `gaussians` Gaussians, forward and backward, reads texels.
  bool takes_texel_reads(std::size_t gaussians) const;

  // forward() + download.
  RenderedImage render(const DeviceModel& model, const Intrinsics& camera, const Pose& cam_from_world,
                       const RenderOptions& options = {});
  // Renders and leaves the outputs on the device (submitted and finished when it
  // returns), keeping every intermediate Backward::record() needs until the next forward.
  void forward(const DeviceModel& model, const Intrinsics& camera, const Pose& cam_from_world,
               const RenderOptions& options = {});
  // Outputs of the last forward(): H*W*3 float32 interleaved RGB with the background
  // composited (what render() downloads), H*W float32 alpha (1 - final transmittance).
  const gpu::Buffer& color_buffer() const;
  const gpu::Buffer& alpha_buffer() const;
  // Per Gaussian of the last forward(), uint32: the tiles its rectangle touches (0: it
  // blends nowhere).
  const gpu::Buffer& tiles_buffer() const;
  // Per Gaussian of the last forward(), uint32: 1 where 3DGS would count it visible (its
  // radii > 0: in front of the near plane, non-degenerate, 3DGS's rectangle on screen),
  // even if it is too faint to blend anywhere; 0 elsewhere. The densification statistics
  // count views by it.
  const gpu::Buffer& visible_buffer() const;

  const FrameStats& last_stats() const { return stats_; }
  // The last forward()'s record; valid is false before the first.
  const ForwardFrame& last_frame() const { return frame_; }

  // Device scratch memory, for the memory report: per Gaussian (projection, tile counts,
  // offsets) and per tile intersection (keys, values and the sort's ping-pong pairs).
  static constexpr std::size_t kScratchBytesPerGaussian = 64 + 4 + 4;
  static constexpr std::size_t kBytesPerIntersection = 8 + 4 + 2 * 12;

 private:
  const gpu::Context* ctx_;
  bool staged_;
  bool texel_reads_;
  gpu::KernelCache kernels_;  // the projection, with and without texel reads
  const gpu::Kernel& project(bool texels);
  gpu::Kernel depth_range_, emit_, ranges_, composite_;
  gpu::PrefixSum scan_;
  gpu::RadixSorter sort_;
  gpu::ScratchBuffer projected_, tiles_, visible_, offsets_, total_, depths_, keys_, values_, tile_ranges_;
  gpu::ScratchBuffer color_, alpha_, depth_, last_, final_T_;
  gpu::Commands cmd_;  // reused every frame
  FrameStats stats_;
  ForwardFrame frame_;
};

}  // namespace splatpose::render
