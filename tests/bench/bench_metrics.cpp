// Pixel metrics at eval scale: N images of 224x224 (default 300, = 15 M pixels), every other
// image with a few square defects whose scores are raised, scores continuous (almost all distinct).
// Run: build/tests/bench/bench_metrics [images]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <random>
#include <vector>

#include "scoring/metrics/metrics.hpp"

using namespace splatpose::metrics;

namespace {
// Wall and process CPU time of f in ms (the CPU time is the steadier number on a shared machine).
struct Ms {
  double wall, cpu;
};
double cpu_now() {
  timespec t{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &t);
  return t.tv_sec * 1e3 + t.tv_nsec * 1e-6;
}
template <class F>
Ms ms(F&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  const double c0 = cpu_now();
  f();
  return {std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count(), cpu_now() - c0};
}
void print(const char* what, const std::vector<Ms>& runs) {
  Ms best{1e30, 1e30};
  for (const Ms& m : runs) best.wall = std::min(best.wall, m.wall), best.cpu = std::min(best.cpu, m.cpu);
  std::printf("  %-44s wall %7.1f ms  cpu %7.1f ms  (best of %zu)\n", what, best.wall, best.cpu, runs.size());
}
}  // namespace

int main(int argc, char** argv) {
  const int images = argc > 1 ? std::atoi(argv[1]) : 300;
  constexpr int S = 224;
  MapSet set;
  set.width = set.height = S;
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  std::uniform_int_distribution<int> pos(0, S - 30), side(2, 28);
  for (int i = 0; i < images; ++i) {
    std::vector<float> map(S * S);
    std::vector<std::uint8_t> mask(S * S, 0);
    for (auto& v : map) v = u(rng);
    if (i % 2) {
      for (int d = 0; d < 3; ++d) {
        const int x0 = pos(rng), y0 = pos(rng), w = side(rng);
        for (int y = y0; y < y0 + w; ++y)
          for (int x = x0; x < x0 + w; ++x) mask[y * S + x] = 255, map[y * S + x] += 0.6f * u(rng);
      }
    }
    set.maps.push_back(std::move(map));
    set.masks.push_back(std::move(mask));
  }
  const double pixels = double(images) * S * S;
  std::printf("%d images x %dx%d = %.1f M pixels\n", images, S, S, pixels / 1e6);
  double v = 0;
  PixelMetrics m;
  std::vector<Ms> t_auroc, t_aupro, t_both, t_sort;
  for (int rep = 0; rep < 3; ++rep) {
    t_auroc.push_back(ms([&] { v = pixel_auroc(set); }));
    t_aupro.push_back(ms([&] { v += aupro(set); }));
    t_both.push_back(ms([&] { m = pixel_metrics(set); }));
    std::vector<float> flat;
    flat.reserve(std::size_t(pixels));
    for (const auto& map : set.maps) flat.insert(flat.end(), map.begin(), map.end());
    t_sort.push_back(ms([&] { std::sort(flat.begin(), flat.end()); }));
  }
  print("pixel_auroc", t_auroc);
  print("aupro", t_aupro);
  print("pixel_metrics (AUROC + AUPRO + PRO curve)", t_both);
  print("baseline: std::sort of the raw floats only", t_sort);
  std::printf("pixel AUROC %.6f, AUPRO %.6f, %d regions, PRO curve %zu vertices (check %.3f)\n", m.pixel_auroc,
              m.aupro, m.regions, m.pro.x.size(), v);
  return 0;
}
