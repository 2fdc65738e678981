#include "scoring/cnn/resize.hpp"

#include <algorithm>
#include <cmath>

#include "engine/core/error.hpp"

namespace splatpose::scoring {

namespace {

struct Taps {
  int first = 0;
  std::vector<double> w;  // normalised
};

// Positions in half-pixel units with integer numerators (as resize_axis.comp computes
// them), so host and device pick the same taps and weights to within one rounding.
int floor_div(long long a, long long b) { return static_cast<int>(a >= 0 ? a / b : -((-a + b - 1) / b)); }

std::vector<Taps> axis_taps(int in, int out) {
  std::vector<Taps> taps(out);
  const long long n = in, m = out;
  for (int d = 0; d < out; ++d) {
    Taps& t = taps[d];
    if (out < in) {
      // centre c = (2d+1) n / 2m; taps j in [floor(c - s + 1/2), floor(c + s + 1/2)), s = n/m;
      // weight 1 - |j + 1/2 - c| / s = 1 - |(2j+1) m - (2d+1) n| / 2n.
      const int lo = std::max(floor_div((2LL * d - 1) * n + m, 2 * m), 0);
      const int hi = std::min(floor_div((2LL * d + 3) * n + m, 2 * m), in);
      t.first = lo;
      double sum = 0;
      for (int j = lo; j < hi; ++j) {
        const long long num = std::llabs((2LL * j + 1) * m - (2LL * d + 1) * n);
        t.w.push_back(std::max(0.0, 1.0 - static_cast<double>(num) / (2.0 * n)));
        sum += t.w.back();
      }
      for (double& w : t.w) w /= sum;
    } else {
      // source s = ((2d+1) n - m) / 2m, clamped at 0.
      const long long num = std::max((2LL * d + 1) * n - m, 0LL);
      const int i0 = std::min(static_cast<int>(num / (2 * m)), in - 1);
      const double f = i0 == in - 1 ? 0.0 : static_cast<double>(num - 2LL * m * i0) / (2.0 * m);
      t.first = i0;
      t.w = {1.0 - f};
      if (i0 + 1 < in) t.w.push_back(f);
    }
  }
  return taps;
}

}  // namespace

std::vector<float> resize_linear(const std::vector<float>& plane, int in_h, int in_w, int out_h, int out_w) {
  if (in_h <= 0 || in_w <= 0 || out_h <= 0 || out_w <= 0 || plane.size() != static_cast<size_t>(in_h) * in_w)
    throw Error("resize_linear: bad sizes");
  const auto xs = axis_taps(in_w, out_w), ys = axis_taps(in_h, out_h);
  std::vector<float> mid(static_cast<size_t>(in_h) * out_w);
  for (int y = 0; y < in_h; ++y)
    for (int x = 0; x < out_w; ++x) {
      double acc = 0;
      for (size_t j = 0; j < xs[x].w.size(); ++j) acc += xs[x].w[j] * plane[static_cast<size_t>(y) * in_w + xs[x].first + j];
      mid[static_cast<size_t>(y) * out_w + x] = static_cast<float>(acc);
    }
  std::vector<float> out(static_cast<size_t>(out_h) * out_w);
  for (int y = 0; y < out_h; ++y)
    for (int x = 0; x < out_w; ++x) {
      double acc = 0;
      for (size_t j = 0; j < ys[y].w.size(); ++j) acc += ys[y].w[j] * mid[(ys[y].first + j) * out_w + x];
      out[static_cast<size_t>(y) * out_w + x] = static_cast<float>(acc);
    }
  return out;
}

}  // namespace splatpose::scoring
