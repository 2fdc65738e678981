#pragma once
// Host-side Gaussian splatting model: structure of arrays in the units the .ply stores
// (log-scales, logit opacity, unnormalised quaternions), so reading and writing a file
// never changes a bit and the device buffers are plain copies of these arrays.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "engine/dataset/camera.hpp"

namespace splatpose::splat {

// Storage always holds the full degree-3 rest block; coefficients above sh_degree are
// ignored by the renderers and not written to a .ply.
inline constexpr int kShRestPerChannel = 15;
inline constexpr int kShRestPerGaussian = 3 * kShRestPerChannel;  // 45

// The band-0 SH constant: a Gaussian's base colour is 0.5 + kShC0 * f_dc (project_common.glsl has
// its own copy, as GLSL cannot include this header).
inline constexpr double kShC0 = 0.28209479177387814;

// Number of rest (non-DC) SH coefficients per colour channel for a degree: 0, 3, 8, 15.
constexpr int sh_rest_per_channel(int degree) { return (degree + 1) * (degree + 1) - 1; }

struct GaussianModel {
  int sh_degree = 0;                  // 0..3
  std::vector<float> positions;       // 3N: x y z (world)
  std::vector<float> log_scales;      // 3N: log of the per-axis standard deviation
  std::vector<float> rotations;       // 4N: w x y z, not necessarily normalised
  std::vector<float> opacity_logits;  // N
  std::vector<float> sh_dc;           // 3N: f_dc_0..2 (r g b)
  // 45N, channel-major as in the .ply: sh_rest[g*45 + c*15 + (k-1)] is coefficient k
  // (1..15) of colour channel c.
  std::vector<float> sh_rest;

  std::size_t size() const { return opacity_logits.size(); }
  // N Gaussians, every value zero except the quaternion (1, 0, 0, 0).
  void resize(std::size_t n);
  float& rest(std::size_t g, int channel, int k) { return sh_rest[g * kShRestPerGaussian + channel * kShRestPerChannel + (k - 1)]; }
  float rest(std::size_t g, int channel, int k) const { return sh_rest[g * kShRestPerGaussian + channel * kShRestPerChannel + (k - 1)]; }

  // Throws Error("Gaussian model: <problem>") if sh_degree is outside 0..3, an array's
  // size disagrees with size(), a value is NaN or infinite, or a quaternion is zero.
  void validate() const;
};

// Hard cases for the renderer tests, each a fraction of the n Gaussians (the rest are
// ordinary ones). Positions are drawn in the view of `camera` (OpenCV, looking down +z):
// x/z within +-tan_half_x, y/z within +-tan_half_y, z in [depth_min, depth_max].
struct RandomSceneOptions {
  Pose camera;                  // the scene is placed in front of this camera
  double tan_half_x = 0.6;      // half-width of the populated view cone (x/z)
  double tan_half_y = 0.45;
  double depth_min = 1.0;
  double depth_max = 5.0;
  double log_scale_mean = -3.0;  // ordinary Gaussians: log-scale ~ N(mean, stddev) per axis
  double log_scale_stddev = 0.5;

  double behind_fraction = 0;  // camera-space z in [-3, 0.15]: behind the camera or the near plane
  double large_fraction = 0;   // log-scales in [-0.7, 0.7]: covering much of the image
  double small_fraction = 0;   // log-scales in [-10, -7]: far below a pixel
  double flat_fraction = 0;    // one log-scale exactly -20: degenerate, flat
  // Centre within 10 % of the cone's edge (|x/z| ~ tan_half_x or |y/z| ~ tan_half_y); with
  // tan_half_x = W / (2 fx), tan_half_y = H / (2 fy) that straddles the image border.
  double border_fraction = 0;
  // Opacity logits in [-7, -3] (opacity 0.0009-0.047): below and near the 1/255 alpha
  // cut, where the renderer's tile box shrinks or the Gaussian is culled.
  double faint_fraction = 0;
};

// Deterministic for a given seed on every platform (own generator, no std distributions).
// Opacity logits in [-2, 5] (faint ones: [-7, -3]), DC in [-1.5, 1.5], rest coefficients ~ N(0, 0.15) up to
// sh_degree (zero above), quaternions with random norm in [0.5, 2].
GaussianModel random_scene(std::uint64_t seed, std::size_t n, int sh_degree, const RandomSceneOptions& options = {});

}  // namespace splatpose::splat
