#include "scoring/anomaly_map.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>

#include <Eigen/Dense>

#include "engine/core/error.hpp"
#include "engine/dataset/colour.hpp"
#include "scoring/cnn/reference_cnn.hpp"

namespace splatpose::scoring {

std::vector<float> squared_difference(const Tensor& a, const Tensor& b) {
  if (!a.same_shape(b)) throw Error("anomaly map: query and render features differ in shape");
  std::vector<double> acc(a.plane_size(), 0.0);
  for (int c = 0; c < a.channels; ++c) {
    const float* pa = a.plane(c);
    const float* pb = b.plane(c);
    for (size_t p = 0; p < acc.size(); ++p) {
      const double d = static_cast<double>(pa[p]) - pb[p];
      acc[p] += d * d;
    }
  }
  return {acc.begin(), acc.end()};
}

std::vector<float> squared_difference_min_shift(const Tensor& query, const Tensor& render, int radius) {
  if (radius < 0) throw Error("anomaly map: negative shift radius");
  if (radius == 0) return squared_difference(query, render);
  if (!query.same_shape(render)) throw Error("anomaly map: query and render features differ in shape");
  const int h = query.height, w = query.width;
  std::vector<float> best(query.plane_size(), std::numeric_limits<float>::max());
  std::vector<double> acc(query.plane_size());
  for (int dy = -radius; dy <= radius; ++dy)
    for (int dx = -radius; dx <= radius; ++dx) {
      std::fill(acc.begin(), acc.end(), 0.0);
      for (int c = 0; c < query.channels; ++c) {
        const float* q = query.plane(c);
        const float* r = render.plane(c);
        for (int y = 0; y < h; ++y) {
          const int ry = std::clamp(y + dy, 0, h - 1);
          for (int x = 0; x < w; ++x) {
            const double d = static_cast<double>(q[y * w + x]) - r[ry * w + std::clamp(x + dx, 0, w - 1)];
            acc[static_cast<size_t>(y) * w + x] += d * d;
          }
        }
      }
      for (size_t p = 0; p < acc.size(); ++p) best[p] = std::min(best[p], static_cast<float>(acc[p]));
    }
  return best;
}

namespace {

// Source coordinate of one output pixel: index pair and weight of the second.
struct Sample {
  int i0, i1;
  float t;
};

std::vector<Sample> bilinear_samples(int in, int out) {
  std::vector<Sample> s(out);
  const double scale = static_cast<double>(in) / out;
  for (int d = 0; d < out; ++d) {
    const double src = std::max((d + 0.5) * scale - 0.5, 0.0);
    const int i0 = std::min(static_cast<int>(src), in - 1);
    s[d] = {i0, std::min(i0 + 1, in - 1), static_cast<float>(src - i0)};
  }
  return s;
}

int reflect(int i, int n) {
  if (n == 1) return 0;
  const int period = 2 * (n - 1);
  i %= period;
  if (i < 0) i += period;
  return i < n ? i : period - i;
}

}  // namespace

std::vector<float> resize_bilinear(const std::vector<float>& plane, int in_h, int in_w, int out_h, int out_w) {
  if (in_h <= 0 || in_w <= 0 || out_h <= 0 || out_w <= 0 || plane.size() != static_cast<size_t>(in_h) * in_w)
    throw Error("resize_bilinear: bad sizes");
  const auto ys = bilinear_samples(in_h, out_h), xs = bilinear_samples(in_w, out_w);
  std::vector<float> out(static_cast<size_t>(out_h) * out_w);
  for (int y = 0; y < out_h; ++y) {
    const float* r0 = plane.data() + static_cast<size_t>(ys[y].i0) * in_w;
    const float* r1 = plane.data() + static_cast<size_t>(ys[y].i1) * in_w;
    const double ty = ys[y].t;
    for (int x = 0; x < out_w; ++x) {
      const Sample& sx = xs[x];
      const double top = r0[sx.i0] + (static_cast<double>(r0[sx.i1]) - r0[sx.i0]) * sx.t;
      const double bottom = r1[sx.i0] + (static_cast<double>(r1[sx.i1]) - r1[sx.i0]) * sx.t;
      out[static_cast<size_t>(y) * out_w + x] = static_cast<float>(top + (bottom - top) * ty);
    }
  }
  return out;
}

std::vector<float> gaussian_kernel(int taps, float sigma) {
  if (taps < 1 || taps % 2 == 0 || !(sigma > 0.0f)) throw Error("gaussian_kernel: need an odd tap count and sigma > 0");
  std::vector<double> k(taps);
  double sum = 0.0;
  for (int i = 0; i < taps; ++i) {
    const double x = i - taps / 2;
    k[i] = std::exp(-x * x / (2.0 * static_cast<double>(sigma) * sigma));
    sum += k[i];
  }
  std::vector<float> out(taps);
  for (int i = 0; i < taps; ++i) out[i] = static_cast<float>(k[i] / sum);
  return out;
}

std::vector<float> gaussian_blur(const std::vector<float>& plane, int h, int w, int taps, float sigma) {
  if (h <= 0 || w <= 0 || plane.size() != static_cast<size_t>(h) * w) throw Error("gaussian_blur: bad sizes");
  const auto k = gaussian_kernel(taps, sigma);
  const int r = taps / 2;
  std::vector<double> tmp(plane.size());
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      double acc = 0.0;
      for (int i = -r; i <= r; ++i) acc += static_cast<double>(k[i + r]) * plane[static_cast<size_t>(y) * w + reflect(x + i, w)];
      tmp[static_cast<size_t>(y) * w + x] = acc;
    }
  std::vector<float> out(plane.size());
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      double acc = 0.0;
      for (int i = -r; i <= r; ++i) acc += k[i + r] * tmp[static_cast<size_t>(reflect(y + i, h)) * w + x];
      out[static_cast<size_t>(y) * w + x] = static_cast<float>(acc);
    }
  return out;
}

float percentile_90(const std::vector<float>& values) {
  if (values.empty()) throw Error("percentile of an empty map");
  std::vector<float> sorted = values;
  const auto at = sorted.begin() + std::ptrdiff_t(sorted.size() * 9 / 10);
  std::nth_element(sorted.begin(), at, sorted.end());
  return *at;
}

void subtract_percentile_90(AnomalyMap& map) {
  const float p90 = percentile_90(map.values);
  for (float& v : map.values) v -= p90;
}

int colour_blur_taps(float sigma) { return 2 * int(std::ceil(3.0f * sigma)) + 1; }

void validate(const MapOptions& o) {
  if (!(o.colour_weight >= 0.0f) || !std::isfinite(o.colour_weight))
    throw Error("anomaly map: colour weight must be finite and >= 0, got " + std::to_string(o.colour_weight));
  if (!(o.colour_sigma > 0.0f) || o.colour_sigma > kMaxColourSigma)
    throw Error("anomaly map: colour sigma must be in (0, " + std::to_string(kMaxColourSigma) + "], got " +
                std::to_string(o.colour_sigma));
  // Symmetric positive definite: symmetric, and every leading principal minor > 0.
  const ColourMetric& m = o.colour_metric;
  bool ok = std::all_of(m.begin(), m.end(), [](float v) { return std::isfinite(v); }) && m[1] == m[3] &&
            m[2] == m[6] && m[5] == m[7];
  if (ok) {
    const double minor2 = double(m[0]) * m[4] - double(m[1]) * m[3];
    const double det = m[0] * (double(m[4]) * m[8] - double(m[5]) * m[7]) -
                       m[1] * (double(m[3]) * m[8] - double(m[5]) * m[6]) +
                       m[2] * (double(m[3]) * m[7] - double(m[4]) * m[6]);
    ok = m[0] > 0 && minor2 > 0 && det > 0;
  }
  if (!ok) throw Error("anomaly map: the colour metric must be a symmetric positive definite 3 x 3 matrix");
}

Tensor lab_difference(const Tensor& query_rgb, const Tensor& render_rgb, float sigma) {
  if (query_rgb.channels != 3 || !query_rgb.same_shape(render_rgb))
    throw Error("colour difference: need two RGB tensors of the same size");
  const int h = query_rgb.height, w = query_rgb.width, taps = colour_blur_taps(sigma);
  std::array<std::vector<float>, 3> q, r;
  for (int c = 0; c < 3; ++c) {
    const std::size_t n = query_rgb.plane_size();
    q[c] = gaussian_blur(std::vector<float>(query_rgb.plane(c), query_rgb.plane(c) + n), h, w, taps, sigma);
    r[c] = gaussian_blur(std::vector<float>(render_rgb.plane(c), render_rgb.plane(c) + n), h, w, taps, sigma);
  }
  auto clamp01 = [](float v) { return std::clamp(double(v), 0.0, 1.0); };
  Tensor out(3, h, w);
  for (std::size_t p = 0; p < out.plane_size(); ++p) {
    const Lab a = srgb_to_lab(clamp01(q[0][p]), clamp01(q[1][p]), clamp01(q[2][p]));
    const Lab b = srgb_to_lab(clamp01(r[0][p]), clamp01(r[1][p]), clamp01(r[2][p]));
    out.plane(0)[p] = float(a.L - b.L);
    out.plane(1)[p] = float(a.a - b.a);
    out.plane(2)[p] = float(a.b - b.b);
  }
  return out;
}

std::vector<float> colour_difference(const Tensor& query_rgb, const Tensor& render_rgb, float sigma,
                                     const ColourMetric& m) {
  const Tensor d = lab_difference(query_rgb, render_rgb, sigma);
  std::vector<float> out(d.plane_size());
  for (std::size_t p = 0; p < out.size(); ++p) {
    const double x[3] = {d.plane(0)[p], d.plane(1)[p], d.plane(2)[p]};
    double s = 0;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) s += x[i] * m[3 * i + j] * x[j];
    out[p] = float(s);
  }
  return out;
}

void ColourErrorMoment::add(const Tensor& d) {
  if (d.channels != 3) throw Error("colour error: need a 3-plane Lab difference");
  for (std::size_t p = 0; p < d.plane_size(); ++p) {
    const double x[3] = {d.plane(0)[p], d.plane(1)[p], d.plane(2)[p]};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) sum_[3 * i + j] += x[i] * x[j];
  }
  pixels_ += long(d.plane_size());
}

ColourMetric ColourErrorMoment::whitening(double lambda) const {
  if (pixels_ == 0) return kDeltaE76Metric;
  Eigen::Matrix3d s;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) s(i, j) = sum_[3 * i + j] / double(pixels_);
  const double trace = s.trace();
  if (!(trace > 1e-12) || !std::isfinite(trace)) return kDeltaE76Metric;
  Eigen::Matrix3d m = (s + lambda * trace / 3 * Eigen::Matrix3d::Identity()).inverse();
  m = 0.5 * (m + m.transpose());
  m *= trace / (m * s).trace();
  ColourMetric out;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) out[3 * i + j] = float(m(i, j));
  return out;
}

namespace {

// ImageNet-normalised 3 x H x W back to RGB in [0, 1].
Tensor imagenet_to_rgb(const Tensor& input) {
  const InputSpec spec = imagenet_input(input.height);
  Tensor out = input;
  for (int c = 0; c < 3; ++c)
    for (std::size_t p = 0; p < out.plane_size(); ++p) out.plane(c)[p] = input.plane(c)[p] * spec.std[c] + spec.mean[c];
  return out;
}

}  // namespace

AnomalyMap anomaly_map_from_features(const Tensor& query_input, const Tensor& render_input,
                                     const std::vector<Tensor>& query_taps, const std::vector<Tensor>& render_taps,
                                     const MapOptions& options) {
  if (query_taps.size() != render_taps.size()) throw Error("anomaly map: query and render have different tap counts");
  validate(options);
  const int h = query_input.height, w = query_input.width;
  std::vector<float> sum = squared_difference(query_input, render_input);
  if (options.colour_weight > 0.0f) {
    const std::vector<float> colour =
        colour_difference(imagenet_to_rgb(query_input), imagenet_to_rgb(render_input), options.colour_sigma,
                          options.colour_metric);
    for (size_t p = 0; p < sum.size(); ++p) sum[p] += options.colour_weight * colour[p];
  }
  for (size_t t = 0; t < query_taps.size(); ++t) {
    const Tensor& q = query_taps[t];
    const auto up = resize_bilinear(squared_difference(q, render_taps[t]), q.height, q.width, h, w);
    for (size_t p = 0; p < sum.size(); ++p) sum[p] += up[p];
  }
  AnomalyMap map;
  map.width = w;
  map.height = h;
  map.values = gaussian_blur(sum, h, w);
  if (options.subtract_p90) subtract_percentile_90(map);
  map.score = *std::max_element(map.values.begin(), map.values.end());
  return map;
}

AnomalyMap anomaly_map_reference(const Network& net, const Image& query, const Image& render,
                                 const MapOptions& options) {
  if (query.width != render.width || query.height != render.height)
    throw Error("anomaly map: query and render differ in size");
  const auto qf = forward_reference(net, prepare_input(query, net.input));
  const auto rf = forward_reference(net, prepare_input(render, net.input));
  // The RGB term is ImageNet-normalised (pipeline.md) whatever the backbone's own input is.
  const InputSpec rgb = imagenet_input(net.input.size);
  return anomaly_map_from_features(prepare_input(query, rgb), prepare_input(render, rgb), qf.taps, rf.taps, options);
}

}  // namespace splatpose::scoring
