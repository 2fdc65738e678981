#include "engine/train/adam.hpp"

#include <shaders/spirv.hpp>

#include <algorithm>
#include <cmath>

#include "engine/core/error.hpp"

namespace splatpose::train {

namespace {
constexpr std::uint32_t kWG = 256;
struct AdamPush {
  std::uint32_t n, flag_bit;
  float step_size, beta1, beta2, eps, sqrt_bc2;
};
}  // namespace

Adam::Adam(const gpu::Context& ctx, AdamSettings settings)
    : ctx_(&ctx),
      settings_(settings),
      texel_reads_(settings_.texel_reads.value_or(ctx.info().prefers_texel_reads())),
      kernels_(ctx) {
  kernel(texel_reads_);  // built now, so a missing capability shows at construction
}

// Storage reads: vec4 views (0-3), flags (4), float views (5-8) of the same buffers for
// the tail. Texel reads: the vec4 views as texels (0-3), and vec4 storage views for the
// writes (9-11).
const gpu::Kernel& Adam::kernel(bool texels) const {
  using enum gpu::BindingKind;
  std::vector<gpu::BindingKind> bindings = gpu::storage_buffers(texels ? 12 : 9);
  if (texels) std::fill_n(bindings.begin(), 4, texel_vec4);
  return kernels_.get({.name = texels ? "adam_texel" : "adam",
                       .spirv = spirv::train_adam({.texel_reads = texels}),
                       .bindings = std::move(bindings),
                       .push_bytes = sizeof(AdamPush),
                       .spec = {kWG}});
}

bool Adam::takes_texel_reads(std::size_t count) const {
  return texel_reads_ && count >= 4 && ctx_->info().fits_texel_view(count / 4);
}

void Adam::record(gpu::Commands& cmd, const gpu::Buffer& param, const gpu::Buffer& grad, const gpu::Buffer& m,
                  const gpu::Buffer& v, std::size_t count, float lr, int step, const gpu::Buffer& flags,
                  std::uint32_t flag_bit) const {
  if (step < 1) throw Error("adam: step counts from 1");
  for (const gpu::Buffer* b : {&param, &grad, &m, &v})
    if (b->size() < count * sizeof(float)) throw Error("adam: buffer " + b->label() + " is too small");
  if (count == 0) return;
  const double bc1 = 1 - std::pow(double(settings_.beta1), step);
  const double bc2 = 1 - std::pow(double(settings_.beta2), step);
  AdamPush p{std::uint32_t(count), flag_bit, float(lr / bc1), settings_.beta1, settings_.beta2, settings_.eps,
             float(std::sqrt(bc2))};
  // One invocation per whole vec4 plus one for the 1-3 floats left over.
  const std::size_t invocations = count / 4 + 1;
  const gpu::Groups groups = gpu::groups_1d(gpu::ceil_div(invocations, kWG), ctx_->info());
  if (takes_texel_reads(count)) {
    // Views of exactly the whole vec4s stepped: the buffers may be larger (they grow by
    // half again), and the check above is on `count`.
    const std::size_t bytes = count / 4 * 16;
    cmd.dispatch(kernel(true),
                 {gpu::Binding(param, 0, bytes), gpu::Binding(grad, 0, bytes), gpu::Binding(m, 0, bytes),
                  gpu::Binding(v, 0, bytes), &flags, &param, &grad, &m, &v, &param, &m, &v},
                 p, groups);
  } else {
    cmd.dispatch(kernel(false), {&param, &grad, &m, &v, &flags, &param, &grad, &m, &v}, p, groups);
  }
}

void adam_reference(std::vector<float>& param, const std::vector<float>& grad, std::vector<float>& m,
                    std::vector<float>& v, float lr, int step, const AdamSettings& s) {
  const double b1 = s.beta1, b2 = s.beta2;
  const double bc1 = 1 - std::pow(b1, step), bc2 = 1 - std::pow(b2, step);
  for (std::size_t i = 0; i < param.size(); ++i) {
    const double g = grad[i];
    const double mi = b1 * m[i] + (1 - b1) * g;
    const double vi = b2 * v[i] + (1 - b2) * g * g;
    m[i] = float(mi);
    v[i] = float(vi);
    param[i] = float(param[i] - (lr / bc1) * mi / (std::sqrt(vi) / std::sqrt(bc2) + s.eps));
  }
}

double exponential_lr(double lr_init, double lr_final, int step, int max_steps) {
  if (max_steps <= 0) return lr_final;
  const double t = std::clamp(double(step) / max_steps, 0.0, 1.0);
  return std::exp(std::log(lr_init) * (1 - t) + std::log(lr_final) * t);
}

}  // namespace splatpose::train
