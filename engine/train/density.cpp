#include "engine/train/density.hpp"

#include <shaders/spirv.hpp>

#include <cmath>

#include "engine/core/error.hpp"

namespace splatpose::train {

namespace {
constexpr std::uint32_t kWG = 256;

struct StatsPush {
  std::uint32_t n;
};
struct ClassifyPush {
  std::uint32_t n, densify;
  float grad_threshold, clone_max_scale, prune_opacity, big_scale, split_factor;
};
struct ScatterPush {
  std::uint32_t n, width, mode;
  float log_split_factor;
};
struct PositionsPush {
  std::uint32_t n, seed_lo, seed_hi, iteration;
};
struct ResetPush {
  std::uint32_t n;
  float max_logit;
};

std::uint32_t lowbias32(std::uint32_t x) {
  x ^= x >> 16;
  x *= 0x7feb352du;
  x ^= x >> 15;
  x *= 0x846ca68bu;
  x ^= x >> 16;
  return x;
}
}  // namespace

Eigen::Vector3f split_normal_sample(std::uint64_t seed, int iteration, std::uint32_t g, std::uint32_t child) {
  const std::uint32_t lo = std::uint32_t(seed), hi = std::uint32_t(seed >> 32);
  const std::uint32_t base = lowbias32(lo ^ lowbias32(hi ^ lowbias32(std::uint32_t(iteration) ^ lowbias32(g * 2u + child))));
  float u[4];
  for (std::uint32_t k = 0; k < 4; ++k) u[k] = float((lowbias32(base + k * 0x9e3779b9u) >> 8) + 1u) * (1.0f / 16777216.0f);
  const double two_pi = 6.283185307179586;
  const double r0 = std::sqrt(-2.0 * std::log(double(u[0]))), r1 = std::sqrt(-2.0 * std::log(double(u[2])));
  return Eigen::Vector3f(float(r0 * std::cos(two_pi * u[1])), float(r0 * std::sin(two_pi * u[1])),
                         float(r1 * std::cos(two_pi * u[3])));
}

DensityControl::DensityControl(const gpu::Context& ctx)
    : ctx_(&ctx),
      stats_(ctx, {.name = "density_stats", .spirv = spirv::train_density_stats, .bindings = gpu::storage_buffers(4), .push_bytes = sizeof(StatsPush), .spec = {kWG}}),
      classify_(ctx, {.name = "density_classify", .spirv = spirv::train_density_classify, .bindings = gpu::storage_buffers(6), .push_bytes = sizeof(ClassifyPush), .spec = {kWG}}),
      scatter_(ctx, {.name = "density_scatter", .spirv = spirv::train_density_scatter, .bindings = gpu::storage_buffers(4), .push_bytes = sizeof(ScatterPush), .spec = {kWG}}),
      positions_(ctx, {.name = "density_split_positions", .spirv = spirv::train_density_split_positions, .bindings = gpu::storage_buffers(6), .push_bytes = sizeof(PositionsPush), .spec = {kWG}}),
      reset_(ctx, {.name = "opacity_reset", .spirv = spirv::train_opacity_reset, .bindings = gpu::storage_buffers(1), .push_bytes = sizeof(ResetPush), .spec = {kWG}}),
      scan_(ctx),
      codes_store_(ctx, "densification codes"),
      counts_store_(ctx, "densification slot counts"),
      offsets_store_(ctx, "densification slot offsets"),
      total_(ctx, 4, "densified count"),
      cmd_(ctx) {
  codes_ = &codes_store_.at_least(4);
}

void DensityControl::record_stats(gpu::Commands& cmd, const DeviceGaussians& model, const gpu::Buffer& visible,
                                  const gpu::Buffer& mean2d_grad) {
  const std::uint32_t n = std::uint32_t(model.size());
  if (n == 0) return;
  if (visible.size() < std::size_t(n) * 4) throw Error("densification: visibility buffer is too small");
  if (mean2d_grad.size() < std::size_t(n) * 8) throw Error("densification: mean2d gradient buffer is too small");
  cmd.dispatch(stats_, {&mean2d_grad, &visible, &model.grad_accum(), &model.view_count()}, StatsPush{n},
               gpu::groups_1d(gpu::ceil_div(n, kWG), ctx_->info()));
}

std::uint32_t DensityControl::classify(const DeviceGaussians& model, const DensifySettings& s, bool densify) {
  const std::uint32_t n = std::uint32_t(model.size());
  codes_ = &codes_store_.at_least(std::size_t(n) * 4);
  const gpu::Buffer& counts = counts_store_.at_least(std::size_t(n) * 4);
  offsets_ = &offsets_store_.at_least(std::size_t(n) * 4);
  cmd_.stage("densification");
  ClassifyPush p{n, densify ? 1u : 0u, s.grad_threshold, s.clone_max_scale, s.prune_opacity, s.big_scale, s.split_factor};
  cmd_.dispatch(classify_,
                {&model.param(Attribute::kLogScales), &model.param(Attribute::kOpacity), &model.grad_accum(),
                 &model.view_count(), codes_, &counts},
                p, gpu::groups_1d(gpu::ceil_div(n, kWG), ctx_->info()));
  scan_.record(cmd_, counts, *offsets_, n, &total_);
  submit();
  return total_.download<std::uint32_t>(1)[0];
}

void DensityControl::submit() {
  cmd_.submit_and_wait();
  for (const gpu::StageTime& t : cmd_.stage_times()) last_ms_ += t.ms;
}

DensifyOutcome DensityControl::densify(DeviceGaussians& model, const DensifySettings& s) {
  last_ms_ = 0;
  DensifyOutcome out;
  out.before = model.size();
  const std::uint32_t n = std::uint32_t(model.size());
  if (n == 0) return out;
  std::uint32_t total = classify(model, s, s.densify);
  if (s.densify && total > s.max_gaussians) {
    out.capped = true;
    total = classify(model, s, false);
  }
  const DeviceGaussians::Set dst = model.prepare_other(total);
  const gpu::Groups groups = gpu::groups_1d(gpu::ceil_div(n, kWG), ctx_->info());
  cmd_.stage("densification");
  const float log_split = std::log(s.split_factor);
  for (int a = 0; a < kAttributes; ++a) {
    const std::uint32_t width = std::uint32_t(kAttributeFloats[a]);
    if (a == Attribute::kPositions) {
      const PositionsPush p{n, std::uint32_t(s.seed), std::uint32_t(s.seed >> 32), std::uint32_t(s.iteration)};
      cmd_.dispatch(positions_,
                    {&model.param(a), &model.param(Attribute::kLogScales), &model.param(Attribute::kRotations), codes_,
                     offsets_, dst.param[a]},
                    p, groups);
    } else {
      const std::uint32_t mode = a == Attribute::kLogScales ? 2u : 0u;
      cmd_.dispatch(scatter_, {&model.param(a), dst.param[a], codes_, offsets_}, ScatterPush{n, width, mode, log_split},
                    groups);
    }
    cmd_.dispatch(scatter_, {&model.m(a), dst.m[a], codes_, offsets_}, ScatterPush{n, width, 1u, 0.0f}, groups);
    cmd_.dispatch(scatter_, {&model.v(a), dst.v[a], codes_, offsets_}, ScatterPush{n, width, 1u, 0.0f}, groups);
  }
  submit();
  model.flip(total);
  cmd_.stage("densification");
  model.record_zero_stats(cmd_);
  submit();
  out.after = total;
  return out;
}

void DensityControl::record_opacity_reset(gpu::Commands& cmd, const DeviceGaussians& model) {
  const std::uint32_t n = std::uint32_t(model.size());
  if (n == 0) return;
  const float max_logit = float(std::log(0.01 / 0.99));
  cmd.dispatch(reset_, {&model.param(Attribute::kOpacity)}, ResetPush{n, max_logit},
               gpu::groups_1d(gpu::ceil_div(n, kWG), ctx_->info()));
  cmd.fill(model.m(Attribute::kOpacity), 0);
  cmd.fill(model.v(Attribute::kOpacity), 0);
}

}  // namespace splatpose::train
