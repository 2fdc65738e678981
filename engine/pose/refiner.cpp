#include "engine/pose/refiner.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "engine/core/error.hpp"
#include "engine/core/stopwatch.hpp"

namespace splatpose::pose {

PoseRefiner::PoseRefiner(const gpu::Context& ctx, const splat::GaussianModel& model, const RefineOptions& options)
    : options_(options),
      positions_(model.positions),
      rotations_(model.rotations),
      centre_(object_centre(model.positions)),
      backward_(ctx),
      grads_(ctx),
      loss_(ctx, options.lambda_dssim),
      cmd_(ctx),
      target_(ctx, "pose refinement target"),
      grad_color_(ctx, "pose refinement d loss / d colour") {
}

std::vector<std::pair<int, int>> pyramid_levels(const Intrinsics& camera, const RefineOptions& options) {
  int w = camera.width, h = camera.height;
  while (std::max(w, h) > options.max_side && std::min(w, h) / 2 >= options.coarse_side) w /= 2, h /= 2;
  std::vector<std::pair<int, int>> out{{w, h}};
  while (std::min(w, h) / 2 >= options.coarse_side) {
    w /= 2, h /= 2;
    out.emplace_back(w, h);
  }
  std::reverse(out.begin(), out.end());
  return out;
}

const gpu::Buffer& PoseRefiner::upload_target(const Image& query, const Intrinsics& camera) {
  const Image target = query.width == camera.width && query.height == camera.height
                           ? query
                           : resize_image(query, camera.width, camera.height);
  const gpu::Buffer& buffer = target_.at_least(target.pixels.size() * sizeof(float));
  buffer.upload(target.pixels);
  return buffer;
}

double PoseRefiner::evaluate(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                             const Image& query, const Pose& pose, Vector6d* gradient) {
  return loss_at(renderer, model, camera, upload_target(query, camera), pose, gradient);
}

double PoseRefiner::fit_loss(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                             const Image& query, const Pose& pose) {
  const auto finest = pyramid_levels(camera, options_).back();
  return evaluate(renderer, model, camera.scaled_to(finest.first, finest.second), query, pose);
}

double PoseRefiner::loss_at(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                            const gpu::Buffer& target, const Pose& pose, Vector6d* gradient) {
  if (model.size() != positions_.size() / 3)
    throw Error("pose refinement: the device model has " + std::to_string(model.size()) + " Gaussians, the host copy " +
                std::to_string(positions_.size() / 3));
  const gpu::Buffer& grad_color = grad_color_.at_least(std::size_t(camera.width) * camera.height * 3 * sizeof(float));
  renderer.forward(model, camera, pose);
  loss_.record(cmd_, renderer.color_buffer(), target, camera.width, camera.height, grad_color);
  if (gradient) backward_.record(cmd_, renderer, model, grad_color, grads_);
  cmd_.submit_and_wait();
  const double loss = loss_.read_values().loss;
  if (gradient) {
    const std::size_t n = model.size();
    const auto gp = grads_.buffer(render::DeviceModel::kPositions).download<float>(3 * n);
    const auto gq = grads_.buffer(render::DeviceModel::kRotations).download<float>(4 * n);
    *gradient = twist_gradient(pose, object_frame(pose, centre_), positions_, rotations_, gp, gq);
  }
  return loss;
}

std::vector<std::size_t> PoseRefiner::screen(render::Renderer& renderer, const render::DeviceModel& model,
                                             const Intrinsics& camera, const gpu::Buffer& target,
                                             const std::vector<Pose>& starts) {
  std::vector<std::size_t> racing(starts.size());
  for (std::size_t i = 0; i < racing.size(); ++i) racing[i] = i;
  const std::size_t keep = std::size_t(std::max(1, options_.race));
  if (starts.size() <= keep) return racing;
  // One render each, forward only: a cheap look at which sides of the part match at all.
  std::vector<double> loss(starts.size());
  for (std::size_t i = 1; i < starts.size(); ++i) loss[i] = loss_at(renderer, model, camera, target, starts[i], nullptr);
  std::stable_sort(racing.begin() + 1, racing.end(), [&](std::size_t a, std::size_t b) { return loss[a] < loss[b]; });
  racing.resize(keep);
  return racing;
}

namespace {

// Adam on the 6 step coordinates; each step is taken from the current pose (the moments
// carry over as in iNeRF: the tangent spaces of nearby poses nearly agree).
struct PoseAdam {
  Vector6d m = Vector6d::Zero(), v = Vector6d::Zero();
  int t = 0;
  Vector6d step(const Vector6d& g, const Vector6d& lr) {
    constexpr double b1 = 0.9, b2 = 0.999, eps = 1e-12;
    ++t;
    m = b1 * m + (1 - b1) * g;
    v = b2 * v + (1 - b2) * g.cwiseProduct(g);
    const double c1 = 1 - std::pow(b1, t), c2 = 1 - std::pow(b2, t);
    Vector6d out;
    for (int i = 0; i < 6; ++i) out[i] = -lr[i] * (m[i] / c1) / (std::sqrt(v[i] / c2) + eps);
    return out;
  }
};

}  // namespace

// The device sums the loss and its gradient with atomics in no fixed order, so one pose's loss
// repeats only to about 1e-6 relative: a start that ties the incumbent within that would win or
// lose by chance (two starts at one pose do), and the refined pose, and the score at it, would
// differ between two runs on the same image. A challenger must be lower by more than that.
static bool clearly_lower(double loss, double than) { return loss < than * (1 - 1e-5); }

Refinement PoseRefiner::refine(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                               const Image& query, const std::vector<Pose>& starts) {
  if (starts.empty()) throw Error("pose refinement: no start pose");
  const auto t0 = Clock::now();
  const auto sizes = pyramid_levels(camera, options_);
  Refinement r;

  struct Descent {
    Pose pose, best;
    double best_loss = std::numeric_limits<double>::infinity();
    PoseAdam adam;
  };
  // `count` steps of `d` at pyramid level `level` against `target`, keeping the
  // lowest-loss pose seen.
  auto descend = [&](Descent& d, std::size_t level, const Intrinsics& cam, const gpu::Buffer& target, int count) {
    const double scale = std::ldexp(1.0, -int(level));
    for (int i = 0, stale = 0; i < count && stale < options_.patience; ++i) {
      Vector6d g;
      const double loss = loss_at(renderer, model, cam, target, d.pose, &g);
      ++r.iterations;
      if (loss < d.best_loss * (1 - 1e-4)) stale = 0; else ++stale;
      if (clearly_lower(loss, d.best_loss)) d.best_loss = loss, d.best = d.pose;
      const double decay = std::pow(0.2, double(i) / std::max(1, count - 1));
      Vector6d lr;
      lr << Eigen::Vector3d::Constant(options_.rotation_step * scale * decay),
          Eigen::Vector3d::Constant(options_.translation_step * scale * decay);
      d.pose = apply_twist(d.pose, object_frame(d.pose, centre_), d.adam.step(g, lr));
    }
  };

  // The race's winner and the finalists - 1 lowest of the others go on through the finer
  // levels, each from its own best pose; the lowest at the finest level wins (a coarse level
  // may not tell two sides of a part apart).
  struct Finalist {
    Descent d;
    std::size_t start;
  };
  std::vector<Finalist> finalists;
  Intrinsics cam;
  const gpu::Buffer* target = nullptr;
  for (std::size_t level = 0; level < sizes.size(); ++level) {
    cam = camera.scaled_to(sizes[level].first, sizes[level].second);
    target = &upload_target(query, cam);
    if (level == 0) {
      // The starts race at the coarsest level, the first start first (it wins ties).
      const std::vector<std::size_t> racing = screen(renderer, model, cam, *target, starts);
      for (std::size_t s : racing) {
        Descent d;
        d.pose = d.best = starts[s];
        descend(d, 0, cam, *target, racing.size() > 1 ? options_.start_iterations : 0);
        finalists.push_back({d, s});
      }
      // The race's winner first: the first start unless another is clearly lower (losses
      // repeat only to about 1e-6); then the others, lowest first.
      std::size_t won = 0;
      for (std::size_t i = 1; i < finalists.size(); ++i)
        if (clearly_lower(finalists[i].d.best_loss, finalists[won].d.best_loss)) won = i;
      const auto at = finalists.begin() + std::ptrdiff_t(won);
      std::rotate(finalists.begin(), at, at + 1);
      std::stable_sort(finalists.begin() + 1, finalists.end(),
                       [](const Finalist& a, const Finalist& b) { return a.d.best_loss < b.d.best_loss; });
      finalists.resize(std::min(finalists.size(), std::size_t(std::max(1, options_.finalists))));
    }
    for (Finalist& f : finalists) {
      if (level > 0) f.d.adam = {};  // the gradient's scale changes with the image size
      f.d.pose = f.d.best;
      f.d.best_loss = std::numeric_limits<double>::infinity();
      descend(f.d, level, cam, *target, options_.iterations);
    }
  }
  const Finalist* winner = &finalists.front();
  for (const Finalist& f : finalists)
    if (clearly_lower(f.d.best_loss, winner->d.best_loss)) winner = &f;
  const Descent& best = winner->d;
  const std::size_t chosen = winner->start;

  // Judged at the finest level against the first start: the result must earn its place.
  // best_loss is already the finest level's loss of best.best.
  r.width = cam.width;
  r.height = cam.height;
  r.initial_loss = loss_at(renderer, model, cam, *target, starts[0], nullptr);
  r.improved = clearly_lower(best.best_loss, r.initial_loss);
  r.loss = r.improved ? best.best_loss : r.initial_loss;
  r.cam_from_world = r.improved ? best.best : starts[0];
  r.start = r.improved ? chosen : 0;
  r.ms = ms_since(t0);
  return r;
}

}  // namespace splatpose::pose
