#include "engine/train/trainer.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>

#include "engine/core/error.hpp"
#include "engine/core/rng.hpp"
#include "engine/render/backward.hpp"
#include "engine/render/renderer.hpp"
#include "engine/train/adam.hpp"
#include "engine/train/checkpoint.hpp"
#include "engine/train/density.hpp"
#include "engine/train/loss.hpp"

namespace splatpose::train {

namespace {

using Clock = std::chrono::steady_clock;

// The view of iteration `it` (1-based): each epoch of V iterations visits every view once,
// in a permutation that depends only on (seed, epoch), so a resumed run continues the order.
class ViewOrder {
 public:
  ViewOrder(std::size_t views, std::uint64_t seed) : views_(views), seed_(seed) {}
  std::size_t at(int it) {
    const std::uint64_t epoch = std::uint64_t(it - 1) / views_;
    if (epoch != epoch_ || order_.empty()) {
      epoch_ = epoch;
      order_.resize(views_);
      for (std::size_t i = 0; i < views_; ++i) order_[i] = i;
      Rng rng = Rng::sequence(seed_ ^ (0xa0761d6478bd642full * (epoch + 1)));
      for (std::size_t i = views_ - 1; i > 0; --i) std::swap(order_[i], order_[rng.below(i + 1)]);
    }
    return order_[std::size_t(it - 1) % views_];
  }

 private:
  std::size_t views_;
  std::uint64_t seed_, epoch_ = 0;
  std::vector<std::size_t> order_;
};

void check_options(const std::vector<TrainingView>& views, const TrainOptions& o) {
  if (views.empty()) throw Error("training: no views");
  for (const TrainingView& v : views) {
    if (v.rgb.channels != 3 || v.rgb.width != v.camera.width || v.rgb.height != v.camera.height ||
        v.rgb.pixels.size() != std::size_t(v.rgb.width) * v.rgb.height * 3 || v.rgb.width <= 0)
      throw Error("training: view " + v.name + ": the image is not RGB at the camera's size (" +
                  std::to_string(v.camera.width) + "x" + std::to_string(v.camera.height) + ")");
  }
  auto positive = [](int v, const char* what) {
    if (v <= 0) throw Error(std::string("training: ") + what + " must be positive");
  };
  positive(o.iterations, "iterations");
  positive(o.densify_interval, "densify_interval");
  positive(o.opacity_reset_interval, "opacity_reset_interval");
  positive(o.sh_interval, "sh_interval");
  if (o.max_sh_degree < 0 || o.max_sh_degree > 3) throw Error("training: max_sh_degree must be 0..3");
  if (o.checkpoint_every < 0) throw Error("training: checkpoint_every must not be negative");
  if ((o.checkpoint_every > 0 || o.resume) && o.checkpoint_dir.empty())
    throw Error("training: checkpoints need a checkpoint folder");
  if (!(o.lambda_dssim >= 0 && o.lambda_dssim <= 1)) throw Error("training: lambda_dssim must be in [0, 1]");
}

// Accumulates per-pass GPU times over the run.
struct StageTotals {
  std::vector<std::string> order;
  std::map<std::string, double> ms;
  void add(const std::string& name, double v) {
    if (!ms.count(name)) order.push_back(name);
    ms[name] += v;
  }
};

}  // namespace

TrainResult train_gaussians(const gpu::Context& ctx, const std::vector<TrainingView>& views,
                            const splat::GaussianModel& init, const TrainOptions& o) {
  check_options(views, o);
  const auto t0 = Clock::now();
  const float extent = o.extent > 0 ? o.extent : scene_extent(views);

  DeviceGaussians model(ctx);
  render::DeviceModel view_model(ctx);
  render::Renderer renderer(ctx);
  render::Backward backward(ctx);
  render::Gradients grads(ctx);
  ImageLoss loss(ctx, o.lambda_dssim);
  Adam adam(ctx);
  DensityControl density(ctx);
  gpu::Commands cmd(ctx);
  std::size_t max_pixels = 0;
  for (const TrainingView& v : views) max_pixels = std::max(max_pixels, std::size_t(v.rgb.width) * v.rgb.height);
  gpu::Buffer target(ctx, max_pixels * 12, "training target");
  gpu::Buffer grad_color(ctx, max_pixels * 12, "d loss / d colour");
  gpu::Buffer flags(ctx, 4, "non-finite parameter flags");

  int start = 0;
  std::array<int, kAttributes> steps{};
  if (o.resume) {
    Checkpoint c = read_checkpoint(o.checkpoint_dir);
    if (c.iteration > o.iterations)
      fail_file(o.checkpoint_dir / "checkpoint.json",
                "is at iteration " + std::to_string(c.iteration) + ", past the run's " + std::to_string(o.iterations) +
                    " (resume with at least --iterations " + std::to_string(c.iteration) + ")");
    model.upload(c.model);
    model.upload_state(c.state);
    start = c.iteration;
    steps = c.adam_steps;
    spdlog::debug("training: resumed at iteration {} with {} Gaussians", start, c.model.size());
  } else {
    splat::GaussianModel m = init;
    m.sh_degree = 0;  // 3DGS starts at degree 0 and raises it on schedule
    if (m.size() == 0) throw Error("training: the initial model has no Gaussians");
    model.upload(m);
  }

  TrainResult result;
  StageTotals totals;
  const int max_degree = o.max_sh_degree;
  ViewOrder order(views.size(), o.seed);
  const int lr_steps = o.position_lr_steps > 0 ? o.position_lr_steps : o.iterations;
  std::array<float, kAttributes> lr{};
  lr[Attribute::kLogScales] = o.scaling_lr;
  lr[Attribute::kRotations] = o.rotation_lr;
  lr[Attribute::kOpacity] = o.opacity_lr;
  lr[Attribute::kShDc] = o.sh_dc_lr;
  for (int a = Attribute::kShRestR; a <= Attribute::kShRestB; ++a) lr[a] = o.sh_rest_lr;

  auto checkpoint = [&](int iteration) {
    if (o.checkpoint_dir.empty()) return;
    Checkpoint c;
    c.iteration = iteration;
    c.seed = o.seed;
    c.adam_steps = steps;
    c.model = model.download();
    c.state = model.download_state();
    write_checkpoint(o.checkpoint_dir, c);
  };

  double window_loss = 0, window_psnr = 0;
  int window_count = 0, done_this_run = 0;
  auto window_start = Clock::now();
  int it = start + 1;
  for (; it <= o.iterations; ++it) {
    if (o.stop && o.stop->load()) {
      checkpoint(it - 1);
      result.interrupted = true;
      break;
    }
    if (it % o.sh_interval == 0 && model.sh_degree() < max_degree) model.set_sh_degree(model.sh_degree() + 1);
    const TrainingView& view = views[order.at(it)];
    const std::uint32_t W = std::uint32_t(view.rgb.width), H = std::uint32_t(view.rgb.height);
    target.upload(view.rgb.pixels);

    view_model.bind_external(model.params(), model.size(), model.sh_degree());
    renderer.forward(view_model, view.camera, view.cam_from_world);
    for (const gpu::StageTime& s : renderer.last_stats().stages) {
      totals.add("forward", s.ms);
      totals.add("forward: " + s.name, s.ms);
    }

    // Never on the last iteration: 3DGS saves its model before that iteration's density
    // step, so a run cut short at a reset multiple (--iterations 3000 with the default
    // densify_until 15000) would otherwise end with every opacity reset to 0.01.
    const bool in_densify = it < std::min(o.densify_until, o.iterations);
    const bool densify_now = in_densify && it > o.densify_from && it % o.densify_interval == 0;
    // White background: 3DGS also resets at densify_from.
    const bool reset_now = in_densify && (it % o.opacity_reset_interval == 0 || it == o.densify_from);

    cmd.stage("loss");
    loss.record(cmd, renderer.color_buffer(), target, int(W), int(H), grad_color);
    backward.record(cmd, renderer, view_model, grad_color, grads);
    if (in_densify) {
      cmd.stage("densify stats");
      density.record_stats(cmd, model, renderer.visible_buffer(),
                           o.absolute_gradient ? grads.mean2d_abs() : grads.mean2d());
    }
    // 3DGS replaces the parameter tensors when it densifies (and the opacity when it
    // resets it); the new tensors have no gradient, so that iteration takes no step.
    if (!densify_now) {
      cmd.stage("optimizer");
      cmd.fill(flags, 0);
      lr[Attribute::kPositions] = float(exponential_lr(double(o.position_lr) * extent,
                                                       double(o.position_lr_final) * extent, it, lr_steps));
      for (int a = 0; a < kAttributes; ++a) {
        if (a == Attribute::kOpacity && reset_now) continue;
        ++steps[a];
        // Rest coefficients have zero gradients and moments at degree 0: the step is a no-op.
        if (a >= Attribute::kShRestR && model.sh_degree() == 0) continue;
        adam.record(cmd, model.param(a), grads.buffer(Attribute(a)), model.m(a), model.v(a),
                    model.size() * kAttributeFloats[a], lr[a], steps[a], flags, 1u << a);
      }
    }
    cmd.submit_and_wait();
    for (const gpu::StageTime& s : cmd.stage_times()) {
      const bool bw = s.name.rfind("backward", 0) == 0;
      totals.add(bw ? "backward" : s.name, s.ms);
      if (bw) totals.add(s.name, s.ms);
    }

    const LossValues lv = loss.read_values();
    if (!std::isfinite(lv.loss))
      throw Error("training: the loss became " + std::string(std::isnan(lv.loss) ? "NaN" : "infinite") +
                  " at iteration " + std::to_string(it) + " (view " + view.name + ")");
    if (!densify_now) {
      const std::uint32_t bad = flags.download<std::uint32_t>(1)[0];
      if (bad != 0) {
        int a = 0;
        while (!(bad & (1u << a))) ++a;
        throw Error("training: the " + std::string(attribute_name(a)) +
                    " became NaN or infinite in the optimiser step of iteration " + std::to_string(it));
      }
    }

    if (densify_now) {
      DensifySettings s;
      s.grad_threshold = o.grad_threshold;
      s.clone_max_scale = o.percent_dense * extent;
      s.prune_opacity = o.prune_opacity;
      s.big_scale = it > o.opacity_reset_interval ? 0.1f * extent : 0.0f;
      s.seed = o.seed;
      s.iteration = it;
      s.max_gaussians = o.max_gaussians;
      const DensifyOutcome d = density.densify(model, s);
      totals.add("densification", density.last_gpu_ms());
      spdlog::debug("training: iteration {}: densified {} -> {} Gaussians{}", it, d.before, d.after,
                    d.capped ? " (at the cap: pruned only)" : "");
    }
    if (reset_now) {
      cmd.stage("densification");
      density.record_opacity_reset(cmd, model);
      cmd.submit_and_wait();
      for (const gpu::StageTime& s : cmd.stage_times()) totals.add(s.name, s.ms);
    }

    ++done_this_run;
    result.final_loss = lv.loss;
    result.final_psnr = lv.psnr;
    window_loss += lv.loss;
    window_psnr += lv.psnr;
    ++window_count;
    if (o.on_progress && (it % std::max(1, o.progress_every) == 0 || it == o.iterations)) {
      const auto now = Clock::now();
      const double secs = std::chrono::duration<double>(now - window_start).count();
      Progress p{it, o.iterations, window_loss / window_count, window_psnr / window_count, model.size(),
                 secs > 0 ? window_count / secs : 0.0, 0.0};
      p.eta_s = p.its_per_s > 0 ? (o.iterations - it) / p.its_per_s : 0.0;
      o.on_progress(p);
      window_loss = window_psnr = 0;
      window_count = 0;
      window_start = now;
    }
    if (o.checkpoint_every > 0 && it % o.checkpoint_every == 0 && it < o.iterations) checkpoint(it);
  }
  result.iterations_done = result.interrupted ? it - 1 : std::max(start, o.iterations);
  if (!result.interrupted && !o.checkpoint_dir.empty() && done_this_run > 0) checkpoint(result.iterations_done);

  result.model = model.download();
  result.seconds = std::chrono::duration<double>(Clock::now() - t0).count();
  if (done_this_run > 0)
    for (const std::string& name : totals.order)
      result.stage_ms_per_iteration.push_back({name, totals.ms[name] / done_this_run});
  return result;
}

}  // namespace splatpose::train
