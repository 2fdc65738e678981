// Training benchmark (numbers, never pass/fail).
//
//   bench_train                       one training iteration at 400x400 with 100 k Gaussians:
//                                     wall ms and per-pass GPU ms; densification amortised
//   bench_train --quality OBJ [--iterations N] [--size PX] [--init-count N] [--init-radius R]
//               [--ref-fraction F] [--seed N]
//                                     trains on OBJ's references (random init in a ball
//                                     around the origin), then renders the good queries at
//                                     their true poses (ground_truth/query_poses.json) and
//                                     reports PSNR / SSIM (3DGS SSIM), time and Gaussians
//   bench_train --quality OBJ --model MODEL_DIR_or_PLY [--size PX]
//                                     no training: the same report for a model `splatpose
//                                     train` wrote (the quality benchmark), or a
//                                     checkpoint's model-NNNNNNN.ply
//   --core-features                   any mode: a context without the optional features
//                                     (ContextOptions::core_features_only), so every
//                                     kernel takes its fallback
//   --per-view                        with --quality: also one line per good query (PSNR,
//                                     SSIM, angle to the nearest reference camera, polar
//                                     angle, camera distance), worst first
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <map>
#include <string>

#include "engine/core/error.hpp"
#include "engine/dataset/madsim.hpp"
#include "engine/dataset/transforms.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/model.hpp"
#include "engine/splat/ply.hpp"
#include "engine/train/density.hpp"
#include "engine/train/loss.hpp"
#include "engine/train/trainer.hpp"

using namespace splatpose;

namespace {

int speed(const gpu::Context& ctx) {
  const int size = 400;
  const Intrinsics k{size, size, 1.2 * size, 1.2 * size, size / 2.0, size / 2.0};
  splat::RandomSceneOptions so;
  so.tan_half_x = so.tan_half_y = 0.45;
  so.depth_min = 2;
  so.depth_max = 5;
  so.log_scale_mean = -4.0;  // ~2 cm at 2-5 m: about 5-10 px, a trained scene's mix
  const splat::GaussianModel model = splat::random_scene(1, 100000, 3, so);
  // Target: the same scene rendered with other colours, so gradients are dense.
  splat::GaussianModel other = model;
  for (float& v : other.sh_dc) v = -v;
  render::DeviceModel dm(ctx);
  dm.upload(other);
  render::Renderer renderer(ctx);
  train::TrainingView view{"bench", renderer.render(dm, k, Pose{}).rgb, k, Pose{}};

  train::TrainOptions o;
  o.iterations = 12;
  o.densify_until = 0;
  o.sh_interval = 1;  // degree 3 from iteration 3 on: the full SH cost
  o.extent = 5;
  std::vector<double> wall;
  auto last = std::chrono::steady_clock::now();
  o.progress_every = 1;
  o.on_progress = [&](const train::Progress&) {
    const auto now = std::chrono::steady_clock::now();
    wall.push_back(std::chrono::duration<double, std::milli>(now - last).count());
    last = now;
  };
  // Warm-up: llvmpipe compiles a kernel at its first dispatch, inside the GPU timestamps,
  // unless Mesa's disk cache has it (the first run after a shader change does not: its
  // stage means came out up to twice the steady ones). A short run first fills the cache.
  {
    train::TrainOptions w = o;
    w.iterations = 4;
    w.on_progress = nullptr;
    splat::GaussianModel warm = model;
    train::train_gaussians(ctx, {view}, warm, w);
  }
  splat::GaussianModel init = model;
  const train::TrainResult r = train::train_gaussians(ctx, {view}, init, o);
  double tail = 0;
  for (std::size_t i = 4; i < wall.size(); ++i) tail += wall[i];
  tail /= double(wall.size() - 4);
  std::printf("train iteration, 400x400, 100k Gaussians, SH degree 3 (device: %s%s)\n", ctx.info().name.c_str(),
              ctx.info().core_features_only ? ", core features only" : "");
  std::printf("  wall %.1f ms/iteration (mean of iterations 5-12)\n", tail);
  std::printf("  GPU ms/iteration (mean of all 12, SH degree 0-3, after a 4-iteration warm-up run):\n");
  for (const gpu::StageTime& s : r.stage_ms_per_iteration) std::printf("    %-28s %8.2f\n", s.name.c_str(), s.ms);

  // Densification of the 100 k model with a tenth selected, amortised over 1000 iterations.
  train::DeviceGaussians g(ctx);
  g.upload(model);
  std::vector<float> state = g.download_state();
  const std::size_t n = model.size(), stats = state.size() - 2 * n;
  for (std::size_t i = 0; i < n; ++i) {
    state[stats + i] = i % 10 == 0 ? 1e-3f : 0.0f;
    state[stats + n + i] = 1;
  }
  g.upload_state(state);
  train::DensityControl dc(ctx);
  train::DensifySettings s;
  s.clone_max_scale = 0.05f;
  const auto t0 = std::chrono::steady_clock::now();
  const train::DensifyOutcome d = dc.densify(g, s);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  std::printf("  densification %zu -> %zu: %.1f ms wall, %.1f ms GPU = %.3f ms/iteration at interval 1000\n", d.before,
              d.after, ms, dc.last_gpu_ms(), dc.last_gpu_ms() / 1000);
  return 0;
}

void evaluate(const gpu::Context& ctx, const MadSimObject& obj, const std::string& root, const splat::GaussianModel& model,
              bool per_view = false);

int quality(const gpu::Context& ctx, const std::string& root, int iterations, int size, std::size_t init_count,
            float init_radius, double ref_fraction, std::uint64_t seed) {
  LoadOptions lo;
  if (size > 0) lo.size = size;
  const MadSimObject obj = open_madsim(root, lo);
  std::vector<train::TrainingView> views;
  for (int i : train::choose_reference_subset(int(obj.references.size()), ref_fraction, seed)) {
    const ReferenceView& r = obj.references[std::size_t(i)];
    views.push_back({r.name, load_rgb(obj, r.image_path), obj.intrinsics, r.cam_from_world});
  }
  train::TrainOptions o;
  o.iterations = iterations;
  o.seed = seed;
  o.densify_until = std::min(o.densify_until, iterations);
  o.progress_every = std::max(1, iterations / 20);
  o.on_progress = [](const train::Progress& p) {
    std::printf("  iter %6d/%d  loss %.4f  PSNR %6.2f  %8zu Gaussians  %5.2f it/s  ETA %.0f s\n", p.iteration,
                p.iterations, p.loss, p.psnr, p.gaussians, p.its_per_s, p.eta_s);
    std::fflush(stdout);
  };
  const float radius = init_radius > 0 ? init_radius : 0.35f * float(views[0].cam_from_world.center().norm());
  const splat::GaussianModel init = train::init_random(Eigen::Vector3f::Zero(), radius, init_count, seed);
  std::printf("quality: %s at %dx%d, %zu references, %d iterations, random init %zu in r=%.2f (device: %s)\n",
              root.c_str(), obj.intrinsics.width, obj.intrinsics.height, views.size(), iterations, init_count, radius,
              ctx.info().name.c_str());
  const train::TrainResult r = train::train_gaussians(ctx, views, init, o);
  std::printf("  trained in %.1f s (%.2f it/s), %zu Gaussians, final training-view PSNR %.2f dB\n", r.seconds,
              r.iterations_done / r.seconds, r.model.size(), r.final_psnr);
  evaluate(ctx, obj, root, r.model);
  std::printf("  GPU ms/iteration:\n");
  for (const gpu::StageTime& s : r.stage_ms_per_iteration) std::printf("    %-28s %8.2f\n", s.name.c_str(), s.ms);
  return 0;
}

// The good queries of `root` rendered at their true poses, against the query files.
void evaluate(const gpu::Context& ctx, const MadSimObject& obj, const std::string& root, const splat::GaussianModel& model,
              bool per_view) {
  const Transforms q = read_transforms(std::filesystem::path(root) / "ground_truth" / "query_poses.json");
  render::DeviceModel dm(ctx);
  dm.upload(model);
  render::Renderer renderer(ctx);
  train::ImageLoss metric(ctx);
  const std::size_t px = std::size_t(obj.intrinsics.width) * obj.intrinsics.height;
  gpu::Buffer a(ctx, px * 12, "render"), b(ctx, px * 12, "query"), gr(ctx, px * 12, "unused gradient");
  double psnr = 0, ssim = 0, host_psnr = 0, min_psnr = 1e9, min_ssim = 1e9;
  int count = 0;
  struct PerView {
    std::string name;
    double psnr, ssim, nearest_deg, polar_deg, distance;
  };
  std::vector<PerView> views;
  for (const TransformsFrame& f : q.frames) {
    if (f.file_path.find("/good/") == std::string::npos) continue;
    const Image img = load_rgb(obj, std::filesystem::path(root) / f.file_path);
    const Image out = renderer.render(dm, obj.intrinsics, f.pose()).rgb;
    a.upload(out.pixels);
    b.upload(img.pixels);
    gpu::Commands cmd(ctx);
    metric.record(cmd, a, b, obj.intrinsics.width, obj.intrinsics.height, gr);
    cmd.submit_and_wait();
    const train::LossValues v = metric.read_values();
    double se = 0;  // host cross-check of the device MSE
    for (std::size_t i = 0; i < out.pixels.size(); ++i) se += std::pow(double(out.pixels[i]) - img.pixels[i], 2);
    host_psnr += -10 * std::log10(se / double(out.pixels.size()));
    psnr += v.psnr;
    ssim += v.ssim;
    min_psnr = std::min(min_psnr, v.psnr);
    min_ssim = std::min(min_ssim, v.ssim);
    ++count;
    if (per_view) {
      const Eigen::Vector3d c = f.pose().center();
      double nearest = 180;
      for (const ReferenceView& r : obj.references) {
        const double cosine = std::clamp(c.normalized().dot(r.cam_from_world.center().normalized()), -1.0, 1.0);
        nearest = std::min(nearest, std::acos(cosine) * 180 / M_PI);
      }
      views.push_back({f.file_path, v.psnr, v.ssim, nearest, std::acos(std::clamp(c.normalized().z(), -1.0, 1.0)) * 180 / M_PI,
                          c.norm()});
    }
  }
  std::sort(views.begin(), views.end(), [](const PerView& x, const PerView& y) { return x.psnr < y.psnr; });
  for (const PerView& p : views)
    std::printf("  view %-24s PSNR %6.2f  SSIM %.4f  nearest reference %5.1f deg  polar %5.1f deg  distance %.2f\n",
                p.name.c_str(), p.psnr, p.ssim, p.nearest_deg, p.polar_deg, p.distance);
  if (count == 0) throw Error(root + ": no good queries in ground_truth/query_poses.json");
  std::printf("  %zu Gaussians; good queries at true poses: %d, mean PSNR %.2f dB (host: %.2f dB, min %.2f), "
              "mean SSIM %.4f (min %.4f)\n",
              model.size(), count, psnr / count, host_psnr / count, min_psnr, ssim / count, min_ssim);
}

int evaluate_model(const gpu::Context& ctx, const std::string& root, const std::string& model, int size, bool per_view) {
  LoadOptions lo;
  if (size > 0) lo.size = size;
  const MadSimObject obj = open_madsim(root, lo);
  const std::filesystem::path ply =
      std::filesystem::is_directory(model) ? std::filesystem::path(model) / "point_cloud.ply" : std::filesystem::path(model);
  std::printf("quality: %s at %dx%d, model %s (device: %s)\n", root.c_str(), obj.intrinsics.width,
              obj.intrinsics.height, ply.c_str(), ctx.info().name.c_str());
  evaluate(ctx, obj, root, splat::read_ply(ply), per_view);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::string root, model;
    int iterations = 15000, size = 0;
    std::size_t init_count = 100000;
    float init_radius = 0;
    double ref_fraction = 1.0;
    std::uint64_t seed = 0;
    bool core_features = false, per_view = false;
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      auto next = [&]() -> std::string {
        if (i + 1 >= argc) throw Error("bench_train: " + a + " needs a value");
        return argv[++i];
      };
      if (a == "--quality") root = next();
      else if (a == "--model") model = next();
      else if (a == "--iterations") iterations = std::stoi(next());
      else if (a == "--size") size = std::stoi(next());
      else if (a == "--init-count") init_count = std::stoul(next());
      else if (a == "--init-radius") init_radius = std::stof(next());
      else if (a == "--ref-fraction") ref_fraction = std::stod(next());
      else if (a == "--seed") seed = std::stoull(next());
      else if (a == "--per-view") per_view = true;
      else if (a == "--core-features") core_features = true;
      else throw Error("bench_train: unknown argument " + a);
    }
    gpu::ContextOptions context_options;
    context_options.core_features_only = core_features;
    gpu::Context ctx(context_options);
    if (root.empty()) return speed(ctx);
    if (!model.empty()) return evaluate_model(ctx, root, model, size, per_view);
    return quality(ctx, root, iterations, size, init_count, init_radius, ref_fraction, seed);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_train: %s\n", e.what());
    return 1;
  }
}
