// Gradients storage and the backward passes (shaders/render/composite_backward.comp and
// project_backward.comp, each in several variants).
#include "engine/render/backward.hpp"

#include <shaders/spirv.hpp>

#include "engine/core/error.hpp"
#include "engine/render/push_blocks.hpp"

namespace splatpose::render {

namespace {
constexpr std::uint32_t kProjectWG = 128;
// per Gaussian: mean2d x y, conic a b c, opacity, colour r g b, |mean2d| x y
constexpr std::size_t kAccumFloats = 11;


}  // namespace

Gradients::Gradients(const gpu::Context& ctx) {
  for (const char* name : DeviceModel::kNames) storage_.emplace_back(ctx, std::string("gradients of the ") + name);
  storage_.emplace_back(ctx, "mean2d gradients");
  storage_.emplace_back(ctx, "mean2d gradient magnitudes");
  resize(0);
}

void Gradients::resize(std::size_t gaussians) {
  count_ = gaussians;
  const std::size_t n = std::max<std::size_t>(gaussians, 1);
  for (int a = 0; a < DeviceModel::kAttributes; ++a)
    current_[a] = &storage_[a].at_least(n * DeviceModel::kFloats[a] * sizeof(float));
  mean2d_ = &storage_[DeviceModel::kAttributes].at_least(n * 2 * sizeof(float));
  mean2d_abs_ = &storage_[DeviceModel::kAttributes + 1].at_least(n * 2 * sizeof(float));
}

Backward::Backward(const gpu::Context& ctx)
    : ctx_(&ctx), kernels_(ctx), grad_projected_(ctx, "projected gaussian gradients") {}

void Backward::record(gpu::Commands& cmd, const Renderer& renderer, const DeviceModel& model,
                      const gpu::Buffer& grad_color, Gradients& grads, const BackwardOptions& options) {
  const ForwardFrame& frame = renderer.last_frame();
  if (!frame.valid) throw Error("render: backward before forward()");
  if (model.size() != frame.gaussians)
    throw Error("render: backward with a model of " + std::to_string(model.size()) + " Gaussians, the forward rendered " +
                std::to_string(frame.gaussians));
  const std::size_t pixels = std::size_t(frame.width) * frame.height;
  if (grad_color.size() < pixels * 12)
    throw Error("render: " + grad_color.label() + " is smaller than the " + std::to_string(frame.width) + "x" +
                std::to_string(frame.height) + " colour gradient");
  const gpu::DeviceInfo& info = ctx_->info();
  const bool cas = options.force_cas.value_or(false) || !info.float_atomic_add_buffer;
  // The reduction pays on GPUs (many pixels of a tile hit one Gaussian's accumulators at
  // once); on lavapipe's direct variant it ties with one atomic per pixel (bench_backward).
  const bool reduce = options.subgroup_reduce.value_or(supports_subgroup_reduce(info));
  if (reduce && !supports_subgroup_reduce(info))
    throw Error("render: the subgroup reduction needs subgroup vote and arithmetic");
  const std::uint32_t n = std::uint32_t(model.size());
  grads.resize(n);
  if (n == 0) return;

  using enum gpu::BindingKind;
  // The direct variant reads the Projected records (binding 0) as vec4 texels and the
  // sorted ids (1) as uint texels (blend_inputs.glsl).
  const bool direct = options.direct.value_or(info.type == gpu::DeviceType::cpu);
  const std::uint32_t rows = direct ? kDirectRows : 1;
  const gpu::Kernel& composite = kernels_.get(
      {.name = std::string("composite_backward") + (cas ? "_cas" : "") + (reduce ? "_reduce" : "") +
               (direct ? "_direct" : ""),
       .spirv = spirv::render_composite_backward({.float_atomics = !cas, .reduce = reduce, .texel_reads = direct}),
       .bindings = {direct ? texel_vec4 : storage, direct ? texel_uint : storage, storage, storage, storage, storage,
                    storage},
       .push_bytes = sizeof(CompositePush),
       .spec = {rows, 16 / rows}});
  // The texel variant reads the model (model_bindings), the Projected records as uint
  // texels (8) and the accumulators as float texels (9).
  const bool texels = renderer.takes_texel_reads(n);
  std::vector<gpu::BindingKind> project_bindings = model_bindings(texels, 20);  // + 10 gradients
  if (texels) {
    project_bindings[8] = texel_uint;
    project_bindings[9] = texel_float;
  }
  const gpu::Kernel& project = kernels_.get({.name = texels ? "project_backward_texel" : "project_backward",
                                             .spirv = spirv::render_project_backward({.texel_reads = texels}),
                                             .bindings = std::move(project_bindings),
                                             .push_bytes = sizeof(ViewPush),
                                             .spec = {kProjectWG}});

  const gpu::Buffer& accum = grad_projected_.at_least(std::size_t(n) * kAccumFloats * sizeof(float));
  cmd.stage("backward composite");
  cmd.fill(accum, 0);
  if (frame.intersections > 0) {
    const Eigen::Vector3f& bg = frame.options.background;
    CompositePush c{{bg.x(), bg.y(), bg.z(), 0}, {frame.width, frame.height, frame.grid_x, 0}};
    cmd.dispatch(composite,
                 {frame.projected, gpu::Binding(*frame.values, 0, std::size_t(frame.intersections) * 4),
                  frame.ranges, frame.last, frame.final_T, &grad_color, &accum},
                 c,
                 gpu::groups_1d(std::uint64_t(frame.grid_x) * frame.grid_y, info));
  }

  cmd.stage("backward project");
  const ViewPush p = make_view_push(frame.camera, frame.pose, frame.options.near, n, model.sh_degree());
  using A = DeviceModel;
  cmd.dispatch(project,
               {model.window(A::kPositions), model.window(A::kLogScales), model.window(A::kRotations),
                model.window(A::kOpacity), model.window(A::kShDc), model.window(A::kShRestR),
                model.window(A::kShRestG), model.window(A::kShRestB),
                gpu::Binding(*frame.projected, 0, std::size_t(n) * kProjectedBytes),
                gpu::Binding(accum, 0, std::size_t(n) * kAccumFloats * sizeof(float)),
                &grads.buffer(A::kPositions), &grads.buffer(A::kLogScales), &grads.buffer(A::kRotations),
                &grads.buffer(A::kOpacity), &grads.buffer(A::kShDc), &grads.buffer(A::kShRestR),
                &grads.buffer(A::kShRestG), &grads.buffer(A::kShRestB), &grads.mean2d(), &grads.mean2d_abs()},
               p, gpu::groups_1d(gpu::ceil_div(n, kProjectWG), info));
}

}  // namespace splatpose::render
