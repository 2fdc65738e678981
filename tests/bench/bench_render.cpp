// Forward renderer benchmark: ms per frame (wall and GPU) with the per-pass GPU
// timestamps, the memory report, and the float64 C++ reference on the same scene for a
// ratio (only where it finishes in reasonable time).
//   build/tests/bench/bench_render [--frames N] [--reference-max-gaussians N] [--staged 0|1]
#include <chrono>
#include <cstdio>
#include <cstring>
#include <optional>
#include <string>

#include "render/renderer.hpp"
#include "splat/reference_rasterizer.hpp"

using namespace splatpose;
using Clock = std::chrono::steady_clock;

int main(int argc, char** argv) {
  int frames = 10;
  std::size_t reference_max = 100000;
  std::optional<bool> staged;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--frames")) frames = std::stoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--reference-max-gaussians")) reference_max = std::stoul(argv[i + 1]);
    if (!std::strcmp(argv[i], "--staged")) staged = std::stoi(argv[i + 1]) != 0;
  }
  gpu::Context ctx;
  std::printf("device: %s\n", ctx.info().name.c_str());
  std::printf("memory: model %zu B/Gaussian + scratch %zu B/Gaussian, %zu B per tile intersection\n",
              render::DeviceModel::kBytesPerGaussian, render::Renderer::kScratchBytesPerGaussian,
              render::Renderer::kBytesPerIntersection);
  render::DeviceModel model(ctx);
  render::Renderer renderer(ctx, staged);
  std::printf("compositor: %s\n", renderer.staged() ? "staged through shared memory" : "direct reads");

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
      renderer.render(model, k, o.camera);  // warm-up: buffers grow, pipelines warm
      double wall = 0, gpu = 0;
      std::vector<gpu::StageTime> stages;
      for (int f = 0; f < frames; ++f) {
        auto t0 = Clock::now();
        renderer.render(model, k, o.camera);
        wall += std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
        for (const auto& s : renderer.last_stats().stages) {
          gpu += s.ms;
          auto it = std::find_if(stages.begin(), stages.end(), [&](const auto& x) { return x.name == s.name; });
          if (it == stages.end()) stages.push_back(s);
          else it->ms += s.ms;
        }
      }
      const auto& st = renderer.last_stats();
      std::printf("\n%zu Gaussians, %dx%d: %.1f ms/frame wall, %.1f ms GPU (%zu tile intersections, %.1f MiB scratch)\n",
                  n, size, size, wall / frames, gpu / frames, st.intersections,
                  double(st.intersections * render::Renderer::kBytesPerIntersection +
                         n * render::Renderer::kScratchBytesPerGaussian) / (1 << 20));
      for (const auto& s : stages)
        std::printf("  %-10s %7.2f ms  %4.1f %%\n", s.name.c_str(), s.ms / frames, 100 * s.ms / gpu);
      if (n <= reference_max && size == 400) {
        auto t0 = Clock::now();
        splat::render_reference(scene, k, o.camera);
        double ref_ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
        std::printf("  C++ float64 reference: %.0f ms (device is %.1fx faster)\n", ref_ms, ref_ms / (wall / frames));
      }
    }
  }
}
