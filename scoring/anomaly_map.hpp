#pragma once
// The anomaly map, on the CPU: the reference the device version is tested against.
//   map = sum_c (q_c - r_c)^2 over the ImageNet-normalised 224 px inputs
//       + for each tap: upsample_224(sum_c (qtap_c - rtap_c)^2)   (bilinear, align_corners=false)
//       + colour_weight * d^T M d, d = Lab(blur(q)) - Lab(blur(r))  (the colour term, below)
//   map = gaussian_blur(map, 9 taps, sigma 4, reflect padding)
//   map = map - p90(map)                                           (subtract_p90)
//   score = max(map)
// Without the colour term and the p90 this is SplatPose's map. The CNN taps barely respond to a change
// of colour on an unchanged texture (a stain), while the model's own error at unseen views
// is mostly structure (edges, fine print, sheen): the colour term is what lets a stain
// stand above it. Measured in scoring/README.md.
// Min-max normalisation over a test set is eval's job; one pair is scored alone.
#include <array>
#include <vector>

#include "engine/dataset/image.hpp"
#include "scoring/cnn/network.hpp"
#include "scoring/cnn/tensor.hpp"

namespace splatpose::scoring {

struct AnomalyMap {
  int width = 0;
  int height = 0;
  std::vector<float> values;  // row-major, height * width
  float score = 0.0f;         // max of values

  float at(int x, int y) const { return values[static_cast<size_t>(y) * width + x]; }
};

inline constexpr int kBlurTaps = 9;
inline constexpr float kBlurSigma = 4.0f;

// A symmetric positive definite 3 x 3 metric on CIELAB differences, row-major.
using ColourMetric = std::array<float, 9>;
inline constexpr ColourMetric kDeltaE76Metric{1, 0, 0, 0, 1, 0, 0, 0, 1};

// The colour term: both 224 px RGB inputs blurred (sigma in pixels, reflect padding), then
// the CIELAB difference d per pixel measured as d^T M d, times the weight. M = identity is
// Delta E 1976 squared; train sets M to the whitening of the model's own colour error at
// good views (ColourErrorMoment::whitening), so that a colour change along the directions
// in which the render is routinely off (on the demo's objects mostly one hue axis) counts
// less than one across them (a stain).
struct MapOptions {
  float colour_weight = 5.0f;  // 0: no colour term (models trained before it, and the paper's map)
  float colour_sigma = 1.0f;   // at most kMaxColourSigma
  ColourMetric colour_metric = kDeltaE76Metric;
  // Subtract the map's own 90th percentile (a per-image offset: whatever the whole image
  // shares, e.g. a render that is off everywhere, is not a defect). Image score and pixel
  // threshold stay on the same scale. false: models trained before it.
  bool subtract_p90 = true;
  bool operator==(const MapOptions&) const = default;
};
inline constexpr float kMaxColourSigma = 2.3f;  // keeps the blur within the device kernel's 15 taps
int colour_blur_taps(float sigma);              // 2 ceil(3 sigma) + 1
// Throws Error naming the bad value.
void validate(const MapOptions& options);

// The value below which 90 % of the map lies (element size * 9 / 10 of the sorted values).
float percentile_90(const std::vector<float>& values);
// map.values -= percentile_90(map.values): the subtract_p90 step, shared by the reference
// and the device scorer (which runs it on the host after the download).
void subtract_percentile_90(AnomalyMap& map);

// Lab(blur(q)) - Lab(blur(r)) per pixel of two 3 x H x W sRGB tensors in [0, 1] (each
// blurred channel clamped to [0, 1] first): 3 planes, dL, da, db.
Tensor lab_difference(const Tensor& query_rgb, const Tensor& render_rgb, float sigma);
// d^T M d of lab_difference per pixel.
std::vector<float> colour_difference(const Tensor& query_rgb, const Tensor& render_rgb, float sigma,
                                     const ColourMetric& metric = kDeltaE76Metric);

// The colour error of good views (photo against its render at the known pose), gathered
// over every pixel: the second moment S = E[d d^T] of lab_difference.
class ColourErrorMoment {
 public:
  void add(const Tensor& lab_difference);
  long pixels() const { return pixels_; }
  // M = (S + lambda tr(S)/3 I)^-1, scaled so that the mean of d^T M d over the gathered
  // pixels equals that of |d|^2 (tr S): the colour term keeps its weight against the CNN
  // terms and only its shape changes. lambda bounds how much a direction in which good
  // views never differ can be amplified: at most 1 + 3 / lambda times Delta E 1976 (13 x),
  // so that sensor noise in a hue a grey part never shows is not scored as a defect.
  // Identity when nothing was gathered or the views match exactly.
  ColourMetric whitening(double lambda = kColourWhiteningRidge) const;
  static constexpr double kColourWhiteningRidge = 0.25;

 private:
  std::array<double, 9> sum_{};
  long pixels_ = 0;
};

// sum over channels of (a - b)^2 -> one plane (a.height x a.width). Shapes must match.
std::vector<float> squared_difference(const Tensor& a, const Tensor& b);

// Tolerance to small misregistration: at each position p of `query`, the minimum over
// shifts d in [-radius, radius]^2 of sum_c (query_c(p) - render_c(p + d))^2, the render
// read clamped at the border. radius 0 is squared_difference.
std::vector<float> squared_difference_min_shift(const Tensor& query, const Tensor& render, int radius);

// Bilinear resize of one plane, PyTorch interpolate(mode="bilinear", align_corners=False):
// source = (dst + 0.5) * in / out - 0.5, clamped at 0 (no antialiasing: used to grow).
std::vector<float> resize_bilinear(const std::vector<float>& plane, int in_h, int in_w, int out_h, int out_w);

// Normalised 1-D Gaussian, exp(-x^2 / (2 sigma^2)) for x = -(taps/2)..taps/2.
std::vector<float> gaussian_kernel(int taps, float sigma);

// Separable Gaussian blur with reflect padding (mirror without repeating the edge pixel,
// torch/kornia "reflect"): index -1 reads 1, index n reads n - 2.
std::vector<float> gaussian_blur(const std::vector<float>& plane, int h, int w, int taps = kBlurTaps,
                                 float sigma = kBlurSigma);

// The map from already-computed features: ImageNet-normalised RGB images (3 x S x S) and
// taps of the same network for query and render. Output is S x S. The colour term
// un-normalises the inputs back to RGB.
AnomalyMap anomaly_map_from_features(const Tensor& query_input, const Tensor& render_input,
                                     const std::vector<Tensor>& query_taps, const std::vector<Tensor>& render_taps,
                                     const MapOptions& options = {});

// Full reference: both images (equal size) through prepare_input(net.input) and the
// reference forward for the taps; the RGB term uses ImageNet-normalised 224 px inputs
// (imagenet_input), as pipeline.md specifies, even where the backbone expects [-1, 1].
AnomalyMap anomaly_map_reference(const Network& net, const Image& query, const Image& render,
                                 const MapOptions& options = {});

}  // namespace splatpose::scoring
