// Gradients storage and Renderer::record_backward (the kernels are
// shaders/render/composite_backward*.comp and project_backward{,_texel}.comp over project_backward.glsl).
#include "engine/render/backward.hpp"

#include <shaders/spirv.hpp>

#include "engine/core/error.hpp"
#include "engine/render/renderer.hpp"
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

void Renderer::record_backward(gpu::Commands& cmd, const DeviceModel& model, const gpu::Buffer& grad_color,
                               Gradients& grads, const BackwardOptions& options) {
  if (!frame_.valid) throw Error("render: record_backward() before forward()");
  if (model.size() != frame_.gaussians)
    throw Error("render: record_backward() with a model of " + std::to_string(model.size()) +
                " Gaussians, the forward rendered " + std::to_string(frame_.gaussians));
  const std::size_t pixels = std::size_t(frame_.width) * frame_.height;
  if (grad_color.size() < pixels * 12)
    throw Error("render: " + grad_color.label() + " is smaller than the " + std::to_string(frame_.width) + "x" +
                std::to_string(frame_.height) + " colour gradient");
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

  const bool direct = options.direct.value_or(info.type == gpu::DeviceType::cpu);
  std::optional<gpu::Kernel>& composite = composite_bw_[cas][reduce][direct];
  if (!composite) {
    const std::uint32_t rows = direct ? kDirectRows : 1;
    // [cas][reduce][direct]; the direct kernels read the Projected records (binding 0) as
    // a texel buffer (blend_inputs.glsl). The reduction is compiled in (REDUCE), not
    // specialised, so the other kernels declare no subgroup capability.
    struct Source {
      const char* name;
      std::span<const std::uint32_t> spirv;
    };
    const Source sources[2][2][2] = {
        {{{"composite_backward", spirv::render_composite_backward},
          {"composite_backward_direct", spirv::render_composite_backward_direct}},
         {{"composite_backward_reduce", spirv::render_composite_backward_reduce},
          {"composite_backward_reduce_direct", spirv::render_composite_backward_reduce_direct}}},
        {{{"composite_backward_cas", spirv::render_composite_backward_cas},
          {"composite_backward_cas_direct", spirv::render_composite_backward_cas_direct}},
         {{"composite_backward_cas_reduce", spirv::render_composite_backward_cas_reduce},
          {"composite_backward_cas_reduce_direct", spirv::render_composite_backward_cas_reduce_direct}}}};
    const Source& src = sources[cas][reduce][direct];
    composite.emplace(*ctx_, gpu::KernelDesc{src.name, src.spirv, 7, sizeof(CompositePush), {rows, 16 / rows}, 0,
                                             /*texel_bindings=*/direct ? 0b11u : 0u, 0, 0,
                                             /*uint_texel_bindings=*/direct ? 0b10u : 0u});
  }
  // The texel twin reads the model (kModelTexelBindings), the Projected records as uint
  // texels (8) and the accumulators as float texels (9).
  const bool texels = takes_texel_reads(n);
  std::optional<gpu::Kernel>& project = texels ? project_bw_texel_ : project_bw_;
  if (!project)
    project.emplace(*ctx_, texels ? gpu::KernelDesc{"project_backward_texel", spirv::render_project_backward_texel, 20,
                                                    sizeof(ViewPush), {kProjectWG}, 0,
                                                    kModelTexelBindings | 0x300u, 0,
                                                    kModelFloatTexelBindings | 0x200u, 0x100u}
                                  : gpu::KernelDesc{"project_backward", spirv::render_project_backward, 20,
                                                    sizeof(ViewPush), {kProjectWG}});

  const gpu::Buffer& accum = grad_projected_.at_least(std::size_t(n) * kAccumFloats * sizeof(float));
  cmd.stage("backward composite");
  cmd.fill(accum, 0);
  if (frame_.intersections > 0) {
    const Eigen::Vector3f& bg = frame_.options.background;
    CompositePush c{{bg.x(), bg.y(), bg.z(), 0}, {frame_.width, frame_.height, frame_.grid_x, 0}};
    cmd.dispatch(*composite,
                 {frame_.projected, gpu::Binding(*frame_.values, 0, std::size_t(frame_.intersections) * 4),
                  frame_.ranges, frame_.last, frame_.final_T, &grad_color, &accum},
                 c,
                 gpu::groups_1d(std::uint64_t(frame_.grid_x) * frame_.grid_y, info));
  }

  cmd.stage("backward project");
  const ViewPush p = make_view_push(frame_.camera, frame_.pose, frame_.options.near, n, model.sh_degree());
  using A = DeviceModel;
  cmd.dispatch(*project,
               {model.window(A::kPositions), model.window(A::kLogScales), model.window(A::kRotations),
                model.window(A::kOpacity), model.window(A::kShDc), model.window(A::kShRestR),
                model.window(A::kShRestG), model.window(A::kShRestB),
                gpu::Binding(*frame_.projected, 0, std::size_t(n) * kProjectedBytes),
                gpu::Binding(accum, 0, std::size_t(n) * kAccumFloats * sizeof(float)),
                &grads.buffer(A::kPositions), &grads.buffer(A::kLogScales), &grads.buffer(A::kRotations),
                &grads.buffer(A::kOpacity), &grads.buffer(A::kShDc), &grads.buffer(A::kShRestR),
                &grads.buffer(A::kShRestG), &grads.buffer(A::kShRestB), &grads.mean2d(), &grads.mean2d_abs()},
               p, gpu::groups_1d(gpu::ceil_div(n, kProjectWG), info));
}

}  // namespace splatpose::render
