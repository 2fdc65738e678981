// Pixel metrics at eval scale: N images of 224x224 (default 300, = 15 M pixels), every other
// image with a few square defects whose scores are raised, scores continuous (almost all distinct).
// Run: build/metrics/bench_metrics [images]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>

#include "metrics/metrics.hpp"

using namespace splatpose::metrics;

namespace {
template <class F>
double ms(F&& f) {
  const auto t0 = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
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
  for (int rep = 0; rep < 2; ++rep) {
    const double t_auroc = ms([&] { v = pixel_auroc(set); });
    const double t_aupro = ms([&] { v += aupro(set); });
    const double t_both = ms([&] { m = pixel_metrics(set); });
    std::vector<float> flat;
    flat.reserve(std::size_t(pixels));
    for (const auto& map : set.maps) flat.insert(flat.end(), map.begin(), map.end());
    const double t_sort = ms([&] { std::sort(flat.begin(), flat.end()); });
    std::printf("run %d: pixel_auroc %.1f ms, aupro %.1f ms, pixel_metrics (both, one sort) %.1f ms; "
                "std::sort of the raw floats alone %.1f ms\n",
                rep + 1, t_auroc, t_aupro, t_both, t_sort);
  }
  std::printf("pixel AUROC %.6f, AUPRO %.6f, %d regions, PRO curve %zu vertices (check %.3f)\n", m.pixel_auroc,
              m.aupro, m.regions, m.pro.x.size(), v);
  return 0;
}
