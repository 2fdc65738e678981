// Forward + backward benchmark: ms per frame (wall and GPU) at 400x400 with 100 k
// Gaussians (the object-like scene of bench_render), per-pass GPU timestamps, and the
// accumulation variants side by side: float atomics vs compare-and-swap, each with and
// without the subgroup reduction (where the device has what they need), with 8 or 1
// pixels per invocation.
//   build/tests/bench/bench_backward [--frames N] [--gaussians N] [--size PX]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>

#include "engine/core/stopwatch.hpp"
#include "engine/render/backward.hpp"
#include "engine/render/push_blocks.hpp"
#include "engine/render/renderer.hpp"

using namespace splatpose;

namespace {
void add_stages(std::vector<gpu::StageTime>& into, const std::vector<gpu::StageTime>& from, double& total) {
  for (const auto& s : from) {
    total += s.ms;
    auto it = std::find_if(into.begin(), into.end(), [&](const auto& x) { return x.name == s.name; });
    if (it == into.end()) into.push_back(s);
    else it->ms += s.ms;
  }
}
}  // namespace

int main(int argc, char** argv) {
  int frames = 5, size = 400;
  std::size_t n = 100000;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--frames")) frames = std::stoi(argv[i + 1]);
    if (!std::strcmp(argv[i], "--gaussians")) n = std::stoul(argv[i + 1]);
    if (!std::strcmp(argv[i], "--size")) size = std::stoi(argv[i + 1]);
  }
  gpu::Context ctx;
  const gpu::DeviceInfo& info = ctx.info();
  std::printf("device: %s (float atomic add on buffers: %s, subgroup arithmetic: %s)\n", info.name.c_str(),
              info.float_atomic_add_buffer ? "yes" : "no", info.subgroup_arithmetic ? "yes" : "no");

  // The scene of bench_render: small Gaussians (~1-3 px at 400 px) filling the middle of
  // the view at the distance of the MAD-Sim rig, SH degree 3.
  splat::RandomSceneOptions o;
  o.tan_half_x = 0.22;
  o.tan_half_y = 0.22;
  o.depth_min = 3.2;
  o.depth_max = 4.8;
  o.log_scale_mean = -4.4;
  o.log_scale_stddev = 0.5;
  const splat::GaussianModel scene = splat::random_scene(1, n, 3, o);
  render::DeviceModel model(ctx);
  model.upload(scene);
  render::Renderer renderer(ctx);
  const Intrinsics k = Intrinsics::from_fov_x(0.6911112070083618, size, size);

  // A dense dL/dcolour, as an L1 + SSIM loss gives.
  std::vector<float> G(std::size_t(size) * size * 3);
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-1e-5f, 1e-5f);
  for (float& v : G) v = u(rng);
  gpu::Buffer grad_color(ctx, G.size() * sizeof(float), "dL/dcolour");
  grad_color.upload(G);
  render::Gradients grads(ctx);
  render::Backward backward(ctx);
  gpu::Commands cmd(ctx);

  struct Variant {
    render::BackwardOptions options;
    std::string name;
    double wall_fwd = 0, wall_bwd = 0, gpu_fwd = 0, gpu_bwd = 0;
    std::vector<gpu::StageTime> stages;
  };
  std::vector<Variant> variants;
  for (bool cas : {false, true})
    for (bool reduce : {true, false})
      for (bool direct : {true, false}) {
        if (!cas && !info.float_atomic_add_buffer) continue;
        if (reduce && !render::supports_subgroup_reduce(info)) continue;
        variants.push_back({{cas, reduce, direct},
                            std::string(cas ? "compare-and-swap" : "float atomics") +
                                (reduce ? " + subgroup reduction" : ", one atomic per pixel") +
                                (direct ? ", " + std::to_string(render::kDirectRows) + " pixels per invocation" : ", 1 pixel per invocation")});
      }
  std::printf("%zu Gaussians, %dx%d, %d frames per variant (variants interleaved frame by frame, so a change in "
              "machine load hits them alike)\n", n, size, size, frames);
  for (Variant& v : variants) {  // warm-up: buffers grow, pipelines build
    renderer.forward(model, k, o.camera);
    backward.record(cmd, renderer, model, grad_color, grads, v.options);
    cmd.submit_and_wait();
  }
  for (int f = 0; f < frames; ++f)
    for (Variant& v : variants) {
      auto t0 = Clock::now();
      renderer.forward(model, k, o.camera);
      v.wall_fwd += ms_since(t0);
      add_stages(v.stages, renderer.last_stats().stages, v.gpu_fwd);
      t0 = Clock::now();
      backward.record(cmd, renderer, model, grad_color, grads, v.options);
      cmd.submit_and_wait();
      v.wall_bwd += ms_since(t0);
      add_stages(v.stages, cmd.stage_times(), v.gpu_bwd);
    }
  for (const Variant& v : variants) {
    std::printf("\n%s: forward+backward %.1f ms/frame wall (forward %.1f, backward %.1f); GPU forward %.1f ms, "
                "backward %.1f ms; %zu tile intersections\n",
                v.name.c_str(), (v.wall_fwd + v.wall_bwd) / frames, v.wall_fwd / frames, v.wall_bwd / frames,
                v.gpu_fwd / frames, v.gpu_bwd / frames, renderer.last_stats().intersections);
    for (const auto& s : v.stages)
      std::printf("  %-20s %7.2f ms  %4.1f %%\n", s.name.c_str(), s.ms / frames, 100 * s.ms / (v.gpu_fwd + v.gpu_bwd));
  }
}
