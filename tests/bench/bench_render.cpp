// Forward renderer benchmark: ms per frame (wall and GPU) with the per-pass GPU
// timestamps, the memory report, and the float64 C++ reference on the same scene for a
// ratio (only where it finishes in reasonable time).
//   build/tests/bench/bench_render [--frames N] [--reference-max-gaussians N] [--staged 0|1]
//   build/tests/bench/bench_render --model FILE.ply --poses TRANSFORMS.json --size PX [--frames N]
//     a trained model at the first N cameras of a transforms.json (e.g. the queries' true
//     poses): what one detect render costs, pass by pass
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <optional>
#include <string>
#include <vector>

#include "engine/core/error.hpp"
#include "engine/dataset/transforms.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/ply.hpp"
#include "engine/splat/reference_rasterizer.hpp"

using namespace splatpose;
using Clock = std::chrono::steady_clock;

namespace {

struct Timing {
  double wall = 0, gpu = 0;  // ms per frame
  std::vector<gpu::StageTime> stages;  // ms summed over the frames
};

// Renders every camera `frames` times round-robin after one warm-up per camera.
Timing time_frames(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& k,
                   const std::vector<Pose>& cameras, int frames) {
  for (const Pose& c : cameras) renderer.render(model, k, c);  // buffers grow, pipelines warm
  Timing t;
  for (int f = 0; f < frames; ++f) {
    const auto t0 = Clock::now();
    renderer.render(model, k, cameras[f % cameras.size()]);
    t.wall += std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    for (const auto& s : renderer.last_stats().stages) {
      t.gpu += s.ms;
      auto it = std::find_if(t.stages.begin(), t.stages.end(), [&](const auto& x) { return x.name == s.name; });
      if (it == t.stages.end()) t.stages.push_back(s);
      else it->ms += s.ms;
    }
  }
  t.wall /= frames;
  t.gpu /= frames;
  return t;
}

void print_stages(const Timing& t, int frames) {
  for (const auto& s : t.stages) std::printf("  %-10s %7.2f ms  %4.1f %%\n", s.name.c_str(), s.ms / frames, 100 * s.ms / frames / t.gpu);
}

}  // namespace

int main(int argc, char** argv) try {
  int frames = 10;
  std::size_t reference_max = 100000;
  std::optional<bool> staged;
  std::string model_path, poses_path;
  int size_px = 200;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--frames")) frames = std::stoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--reference-max-gaussians")) reference_max = std::stoul(argv[i + 1]);
    if (!std::strcmp(argv[i], "--staged")) staged = std::stoi(argv[i + 1]) != 0;
    if (!std::strcmp(argv[i], "--model")) model_path = argv[i + 1];
    if (!std::strcmp(argv[i], "--poses")) poses_path = argv[i + 1];
    if (!std::strcmp(argv[i], "--size")) size_px = std::stoi(argv[i + 1]);
  }
  gpu::Context ctx;
  std::printf("device: %s\n", ctx.info().name.c_str());
  std::printf("memory: model %zu B/Gaussian + scratch %zu B/Gaussian, %zu B per tile intersection\n",
              render::DeviceModel::kBytesPerGaussian, render::Renderer::kScratchBytesPerGaussian,
              render::Renderer::kBytesPerIntersection);
  render::DeviceModel model(ctx);
  render::Renderer renderer(ctx, {.staged = staged});
  std::printf("compositor: %s\n", renderer.staged() ? "staged through shared memory" : "direct reads");
  if (!model_path.empty()) {
    if (poses_path.empty()) throw Error("--model needs --poses TRANSFORMS.json");
    const splat::GaussianModel trained = splat::read_ply(model_path);
    model.upload(trained);
    const Transforms tf = read_transforms(poses_path);
    std::vector<Pose> cameras;
    for (const TransformsFrame& f : tf.frames) cameras.push_back(f.pose());
    if (cameras.empty()) throw Error(poses_path + ": no frames");
    cameras.resize(std::min<std::size_t>(cameras.size(), std::size_t(frames)));
    const Intrinsics k = Intrinsics::from_fov_x(tf.camera_angle_x, size_px, size_px);
    const Timing t = time_frames(renderer, model, k, cameras, frames);
    std::printf("%s: %zu Gaussians, %dx%d, %zu cameras: %.1f ms/frame wall, %.1f ms GPU (%zu tile intersections)\n",
                model_path.c_str(), trained.size(), size_px, size_px, cameras.size(), t.wall, t.gpu,
                renderer.last_stats().intersections);
    print_stages(t, frames);
    return 0;
  }

  for (std::size_t n : {std::size_t(100000), std::size_t(1000000)}) {
    // An object-like scene: small Gaussians (~1-3 px at 400 px) filling the middle of the
    // view at the distance of the MAD-Sim rig, SH degree 3.
    splat::RandomSceneOptions o;
    o.tan_half_x = 0.22;
    o.tan_half_y = 0.22;
    o.depth_min = 3.2;
    o.depth_max = 4.8;
    o.log_scale_mean = n >= 1000000 ? -5.2 : -4.4;
    o.log_scale_stddev = 0.5;
    const splat::GaussianModel scene = splat::random_scene(1, n, 3, o);
    model.upload(scene);
    for (int size : {400, 800}) {
      Intrinsics k = Intrinsics::from_fov_x(0.6911112070083618, size, size);
      const Timing t = time_frames(renderer, model, k, {o.camera}, frames);
      const auto& st = renderer.last_stats();
      std::printf("\n%zu Gaussians, %dx%d: %.1f ms/frame wall, %.1f ms GPU (%zu tile intersections, %.1f MiB scratch)\n",
                  n, size, size, t.wall, t.gpu, st.intersections,
                  double(st.intersections * render::Renderer::kBytesPerIntersection +
                         n * render::Renderer::kScratchBytesPerGaussian) / (1 << 20));
      print_stages(t, frames);
      if (n <= reference_max && size == 400) {
        auto t0 = Clock::now();
        splat::render_reference(scene, k, o.camera);
        double ref_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
        std::printf("  C++ float64 reference: %.0f ms (device is %.1fx faster)\n", ref_ms, ref_ms / t.wall);
      }
    }
  }
} catch (const std::exception& e) {
  std::fprintf(stderr, "bench_render: %s\n", e.what());
  return 1;
}
