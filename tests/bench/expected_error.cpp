#include "expected_error.hpp"

#include <algorithm>

#include "engine/core/error.hpp"
#include "engine/vk/commands.hpp"

namespace splatpose::scoring {

namespace {

// The trained geometry with every colour 0.5 at degree 0: never clamped, so the DC
// gradient is C0 times the plain sum of blending weights times dL/dC.
splat::GaussianModel grey_copy(const splat::GaussianModel& model) {
  splat::GaussianModel g = model;
  g.sh_degree = 0;
  std::fill(g.sh_dc.begin(), g.sh_dc.end(), 0.0f);
  std::fill(g.sh_rest.begin(), g.sh_rest.end(), 0.0f);
  return g;
}

}  // namespace

ExpectedErrorAccumulator::ExpectedErrorAccumulator(const gpu::Context& ctx, const splat::GaussianModel& model)
    : grey_(ctx),
      renderer_(ctx),
      backward_(ctx),
      grads_(ctx),
      grad_color_(ctx, "expected error dL/dC"),
      cmd_(ctx, 8),
      numerator_(model.size(), 0.0),
      weight_(model.size(), 0.0) {
  if (model.size() == 0) throw Error("expected error: the model has no Gaussians");
  grey_.upload(grey_copy(model));
}

void ExpectedErrorAccumulator::add_view(const Intrinsics& camera, const Pose& cam_from_world, const AnomalyMap& map) {
  if (map.values.empty()) throw Error("expected error: empty anomaly map");
  const int w = camera.width, h = camera.height;
  const std::vector<float> m = resize_bilinear(map.values, map.height, map.width, h, w);
  render::RenderOptions options;
  options.background = Eigen::Vector3f::Zero();
  const render::RenderedImage frame = renderer_.render(grey_, camera, cam_from_world, options);

  const std::size_t pixels = std::size_t(w) * h;
  std::vector<float> grad(pixels * 3, 0.0f);
  for (std::size_t p = 0; p < pixels; ++p) {
    grad[3 * p] = m[p];
    grad[3 * p + 1] = 1.0f;
    const double empty = 1.0 - std::clamp(double(frame.alpha.pixels[p]), 0.0, 1.0);
    background_sum_ += empty * m[p];
    background_weight_ += empty;
  }
  const gpu::Buffer& grad_buffer = grad_color_.at_least(grad.size() * sizeof(float));
  grad_buffer.upload(grad);
  backward_.record(cmd_, renderer_, grey_, grad_buffer, grads_);
  cmd_.submit_and_wait();
  const std::vector<float> dc = grads_.buffer(render::DeviceModel::kShDc).download<float>(3 * numerator_.size());
  for (std::size_t g = 0; g < numerator_.size(); ++g) {
    numerator_[g] += dc[3 * g] / splat::kShC0;
    weight_[g] += dc[3 * g + 1] / splat::kShC0;
  }
  ++views_;
}

ExpectedError ExpectedErrorAccumulator::result() const {
  ExpectedError e;
  e.views = views_;
  double num = 0, den = 0;
  for (std::size_t g = 0; g < numerator_.size(); ++g) {
    num += numerator_[g];
    den += weight_[g];
  }
  const double mean = den > 0 ? num / den : 0.0;
  // Below this much weight a Gaussian's own estimate is noise: shrink it towards the mean
  // (a prior worth one tenth of a fully covered pixel).
  constexpr double kPrior = 0.1;
  e.per_gaussian.resize(numerator_.size());
  for (std::size_t g = 0; g < numerator_.size(); ++g)
    e.per_gaussian[g] = float((numerator_[g] + kPrior * mean) / (weight_[g] + kPrior));
  e.background = background_weight_ > 0 ? float(background_sum_ / background_weight_) : float(mean);
  return e;
}

splat::GaussianModel expected_error_model(const splat::GaussianModel& model, const ExpectedError& e, float scale) {
  if (e.per_gaussian.size() != model.size())
    throw Error("expected error: made for " + std::to_string(e.per_gaussian.size()) + " Gaussians, the model has " +
                std::to_string(model.size()));
  if (!(scale > 0.0f)) throw Error("expected error: scale must be positive");
  splat::GaussianModel out = model;
  out.sh_degree = 0;
  std::fill(out.sh_rest.begin(), out.sh_rest.end(), 0.0f);
  for (std::size_t g = 0; g < model.size(); ++g) {
    const float dc = float((double(e.per_gaussian[g]) / scale - 0.5) / splat::kShC0);
    for (int c = 0; c < 3; ++c) out.sh_dc[3 * g + c] = dc;
  }
  return out;
}

}  // namespace splatpose::scoring
