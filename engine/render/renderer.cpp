#include "engine/render/renderer.hpp"

#include <shaders/spirv.hpp>

#include <algorithm>
#include <bit>
#include <cmath>

#include "engine/core/error.hpp"
#include "engine/render/push_blocks.hpp"

namespace splatpose::render {

namespace {
constexpr std::uint32_t kProjectWG = 128, kTile = 16;
// depth_range.comp: Gaussians per invocation; kMinDepthBits: the packed keys' depth code.
constexpr std::uint32_t kDepthRangeRun = 32, kMinDepthBits = 14;

struct EmitPush {
  std::uint32_t n, grid_x, tile_shift;
};
struct DepthRangePush {
  std::uint32_t n;
};
struct RangesPush {
  std::uint32_t count, tile_shift;
};
}  // namespace

static bool pick_staged(const gpu::Context& ctx, std::optional<bool> wanted) {
  if (wanted) {
    if (!*wanted && !ctx.info().subgroup_arithmetic)
      throw Error("render: the unstaged compositor needs subgroup arithmetic");
    return *wanted;
  }
  return !(ctx.info().type == gpu::DeviceType::cpu && ctx.info().subgroup_arithmetic);
}

TileKeys tile_keys(std::uint32_t tiles) {
  const std::uint32_t tile_bits = std::uint32_t(std::bit_width(std::max<std::uint32_t>(tiles - 1, 1)));
  if (tile_bits > 12) return {2, 0, 32 + tile_bits};
  const std::uint32_t key_bits = std::min<std::uint32_t>(32, (tile_bits + kMinDepthBits + 7) / 8 * 8);
  return {1, key_bits - tile_bits, key_bits};
}

std::uint32_t packed_depth_code(std::uint32_t bits, float depth, float min_depth, float max_depth) {
  // emit_keys.comp's depth_code(), in float as the shader computes it.
  const float lmin = std::log2(min_depth), span = std::log2(max_depth) - lmin;
  const float top = float((1u << bits) - 1u);
  const float scale = span > 0.0f ? top / span : 0.0f;
  return std::uint32_t(std::clamp((std::log2(depth) - lmin) * scale, 0.0f, top));
}

std::uint32_t packed_tile_key(const TileKeys& layout, std::uint32_t tile, float depth, float min_depth,
                              float max_depth) {
  if (layout.words != 1) throw Error("packed_tile_key: the layout has two words");
  return (tile << layout.tile_shift) | packed_depth_code(layout.tile_shift, depth, min_depth, max_depth);
}

// The staged compositor reads storage buffers; the direct one the Projected records as
// vec4 texels and the sorted ids as uint texels (blend_inputs.glsl).
static gpu::KernelDesc composite_desc(bool staged) {
  using enum gpu::BindingKind;
  if (staged)
    return {.name = "composite",
            .spirv = spirv::render_composite,
            .bindings = gpu::storage_buffers(8),
            .push_bytes = sizeof(CompositePush)};
  return {.name = "composite_direct",
          .spirv = spirv::render_composite_direct,
          .bindings = {texel_vec4, texel_uint, storage, storage, storage, storage, storage, storage},
          .push_bytes = sizeof(CompositePush),
          .spec = {kDirectRows, 16 / kDirectRows}};
}

Renderer::Renderer(const gpu::Context& ctx, const RendererOptions& options)
    : ctx_(&ctx),
      staged_(pick_staged(ctx, options.staged)),
      texel_reads_(options.texel_reads.value_or(ctx.info().prefers_texel_reads())),
      kernels_(ctx),
      depth_range_(ctx, {.name = "depth_range",
                         .spirv = spirv::render_depth_range,
                         .bindings = gpu::storage_buffers(2),
                         .push_bytes = sizeof(DepthRangePush),
                         .spec = {kProjectWG, kDepthRangeRun}}),
      emit_(ctx, {.name = "emit_keys",
                  .spirv = spirv::render_emit_keys,
                  .bindings = gpu::storage_buffers(5),
                  .push_bytes = sizeof(EmitPush),
                  .spec = {kProjectWG}}),
      ranges_(ctx, {.name = "tile_ranges",
                    .spirv = spirv::render_tile_ranges,
                    .bindings = gpu::storage_buffers(2),
                    .push_bytes = sizeof(RangesPush),
                    .spec = {256}}),
      composite_(ctx, composite_desc(staged_)),
      scan_(ctx),
      sort_(ctx),
      projected_(ctx, "projected gaussians"),
      tiles_(ctx, "tiles touched"),
      visible_(ctx, "visible (3DGS radii > 0)"),
      offsets_(ctx, "intersection offsets"),
      total_(ctx, "intersection count"),
      depths_(ctx, "blending depth range"),
      keys_(ctx, "tile/depth keys"),
      values_(ctx, "tile/depth values"),
      tile_ranges_(ctx, "tile ranges"),
      color_(ctx, "rendered colour"),
      alpha_(ctx, "rendered alpha"),
      depth_(ctx, "rendered depth"),
      last_(ctx, "rendered walk length"),
      final_T_(ctx, "rendered final transmittance"),
      cmd_(ctx) {
  project(texel_reads_);  // built now, so a missing capability shows at construction
}

const gpu::Kernel& Renderer::project(bool texels) {
  return kernels_.get({.name = texels ? "project_texel" : "project",
                       .spirv = spirv::render_project({.texel_reads = texels}),
                       .bindings = model_bindings(texels, 11),  // + projected, tiles, visible
                       .push_bytes = sizeof(ViewPush),
                       .spec = {kProjectWG}});
}

bool Renderer::takes_texel_reads(std::size_t gaussians) const {
  // The largest view: project_backward's Projected records, 16 uint texels per Gaussian.
  return texel_reads_ && gaussians > 0 && ctx_->info().fits_texel_view(16 * std::uint64_t(gaussians));
}

const gpu::Buffer& Renderer::color_buffer() const {
  if (!frame_.valid) throw Error("render: color_buffer() before the first forward()");
  return *frame_.color;
}

const gpu::Buffer& Renderer::alpha_buffer() const {
  if (!frame_.valid) throw Error("render: alpha_buffer() before the first forward()");
  return *frame_.alpha;
}

const gpu::Buffer& Renderer::tiles_buffer() const {
  if (!frame_.valid) throw Error("render: tiles_buffer() before the first forward()");
  return *frame_.tiles;
}

const gpu::Buffer& Renderer::visible_buffer() const {
  if (!frame_.valid) throw Error("render: visible_buffer() before the first forward()");
  return *frame_.visible;
}

RenderedImage Renderer::render(const DeviceModel& model, const Intrinsics& k, const Pose& pose,
                               const RenderOptions& options) {
  forward(model, k, pose, options);
  const std::size_t pixels = std::size_t(k.width) * std::size_t(k.height);
  RenderedImage out{Image(k.width, k.height, 3), Image(k.width, k.height, 1), Image(k.width, k.height, 1)};
  frame_.color->download(out.rgb.pixels.data(), pixels * 12);
  frame_.alpha->download(out.alpha.pixels.data(), pixels * 4);
  frame_.depth->download(out.depth.pixels.data(), pixels * 4);
  return out;
}

void Renderer::forward(const DeviceModel& model, const Intrinsics& k, const Pose& pose,
                       const RenderOptions& options) {
  frame_ = {};
  if (k.width <= 0 || k.height <= 0) throw Error("render: empty image size");
  const std::uint32_t n = std::uint32_t(model.size());
  const std::uint32_t W = std::uint32_t(k.width), H = std::uint32_t(k.height);
  const std::uint32_t grid_x = (W + kTile - 1) / kTile, grid_y = (H + kTile - 1) / kTile;
  const std::uint32_t tiles = grid_x * grid_y;
  const gpu::DeviceInfo& info = ctx_->info();
  stats_ = {};
  stats_.gaussians = n;

  const gpu::Buffer& projected = projected_.at_least(std::max<std::size_t>(n, 1) * kProjectedBytes);
  const gpu::Buffer& touched = tiles_.at_least(std::max<std::size_t>(n, 1) * 4);
  const gpu::Buffer& visible = visible_.at_least(std::max<std::size_t>(n, 1) * 4);
  const gpu::Buffer& offsets = offsets_.at_least(std::max<std::size_t>(n, 1) * 4);
  const gpu::Buffer& total = total_.at_least(4);
  const gpu::Buffer& depths = depths_.at_least(8);
  const gpu::Buffer& ranges = tile_ranges_.at_least(std::size_t(tiles) * 8);
  const std::size_t pixels = std::size_t(W) * H;
  const gpu::Buffer& color = color_.at_least(pixels * 12);
  const gpu::Buffer& alpha = alpha_.at_least(pixels * 4);
  const gpu::Buffer& depth = depth_.at_least(pixels * 4);
  const gpu::Buffer& last = last_.at_least(pixels * 4);
  const gpu::Buffer& final_T = final_T_.at_least(pixels * 4);

  // Phase 1: project and count; the count sizes the key buffers.
  const TileKeys layout = tile_keys(tiles);
  gpu::Commands& cmd = cmd_;
  std::uint32_t count = 0;
  if (n > 0) {
    const ViewPush p = make_view_push(k, pose, options.near, n, model.sh_degree());
    using A = DeviceModel;
    cmd.stage("project");
    cmd.dispatch(project(takes_texel_reads(n)),
                 {model.window(A::kPositions), model.window(A::kLogScales), model.window(A::kRotations),
                  model.window(A::kOpacity), model.window(A::kShDc), model.window(A::kShRestR),
                  model.window(A::kShRestG), model.window(A::kShRestB), &projected, &touched, &visible},
                 p, gpu::groups_1d(gpu::ceil_div(n, kProjectWG), info));
    if (layout.words == 1) {  // only the packed keys' depth code uses the range
      cmd.stage("depth range");
      cmd.fill(depths, 0xffffffffu);  // both bounds reduce with atomicMin
      cmd.dispatch(depth_range_, {&projected, &depths}, DepthRangePush{n},
                   gpu::groups_1d(gpu::ceil_div(n, kProjectWG * kDepthRangeRun), info));
    }
    cmd.stage("scan");
    scan_.record(cmd, touched, offsets, n, &total);
    cmd.submit_and_wait();
    stats_.stages = cmd.stage_times();
    count = total.download<std::uint32_t>(1)[0];
    // The scan saturates rather than wraps: a wrapped count would size the key buffers
    // too small and emit_keys would write past them.
    if (count == gpu::PrefixSum::kSaturated)
      throw Error("render: " + std::to_string(n) + " Gaussians at " + std::to_string(W) + "x" + std::to_string(H) +
                  " cover 2^32 or more tile intersections, more than the renderer counts; render at a smaller size");
  }
  stats_.intersections = count;

  // Phase 2: keys, sort, ranges, composite.
  if (count > 0) {
    const gpu::Buffer& keys = keys_.at_least(std::size_t(count) * 4 * layout.words);
    const gpu::Buffer& values = values_.at_least(std::size_t(count) * 4);
    cmd.stage("emit");
    cmd.dispatch(emit_, {&projected, &offsets, &keys, &values, &depths}, EmitPush{n, grid_x, layout.tile_shift},
                 gpu::groups_1d(gpu::ceil_div(n, kProjectWG), info));
    cmd.stage("sort");
    sort_.record(cmd, keys, values, count, layout.words, layout.sort_bits);
    cmd.stage("ranges");
    cmd.fill(ranges, 0);
    cmd.dispatch(ranges_, {&keys, &ranges}, RangesPush{count, layout.tile_shift},
                 gpu::groups_1d(gpu::ceil_div(count, 256), info));
  } else {
    cmd.stage("ranges");
    cmd.fill(ranges, 0);
  }
  cmd.stage("composite");
  CompositePush c{{options.background.x(), options.background.y(), options.background.z(), 0}, {W, H, grid_x, 0}};
  // With no intersections every range is empty and the values binding is never read.
  const gpu::Buffer& sorted_values = count > 0 ? values_.at_least(std::size_t(count) * 4) : touched;
  // The values window is exactly the sorted ids (a texel view on CPU drivers).
  const gpu::Binding values_window(sorted_values, 0, count > 0 ? std::size_t(count) * 4 : 4);
  cmd.dispatch(composite_, {&projected, values_window, &ranges, &color, &alpha, &depth, &last, &final_T}, c,
               gpu::groups_1d(tiles, info));
  cmd.submit_and_wait();
  for (const gpu::StageTime& t : cmd.stage_times()) stats_.stages.push_back(t);

  frame_.valid = true;
  frame_.gaussians = n;
  frame_.width = W;
  frame_.height = H;
  frame_.grid_x = grid_x;
  frame_.grid_y = grid_y;
  frame_.intersections = count;
  frame_.camera = k;
  frame_.pose = pose;
  frame_.options = options;
  frame_.projected = &projected;
  frame_.values = &sorted_values;
  frame_.ranges = &ranges;
  frame_.last = &last;
  frame_.final_T = &final_T;
  frame_.color = &color;
  frame_.alpha = &alpha;
  frame_.depth = &depth;
  frame_.tiles = &touched;
  frame_.visible = &visible;
}

}  // namespace splatpose::render
