#include "engine/splat/model.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

#include "engine/core/error.hpp"
#include "engine/core/rng.hpp"

namespace splatpose::splat {

void GaussianModel::resize(std::size_t n) {
  positions.assign(3 * n, 0.0f);
  log_scales.assign(3 * n, 0.0f);
  rotations.assign(4 * n, 0.0f);
  for (std::size_t g = 0; g < n; ++g) rotations[4 * g] = 1.0f;
  opacity_logits.assign(n, 0.0f);
  sh_dc.assign(3 * n, 0.0f);
  sh_rest.assign(kShRestPerGaussian * n, 0.0f);
}

namespace {

[[noreturn]] void fail_model(const std::string& problem) { throw Error("Gaussian model: " + problem); }

void check_array(const char* name, const std::vector<float>& v, std::size_t per, std::size_t n) {
  if (v.size() != per * n)
    fail_model(std::string(name) + " has " + std::to_string(v.size()) + " values, expected " + std::to_string(per * n) +
               " (" + std::to_string(per) + " x " + std::to_string(n) + " Gaussians)");
  for (std::size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i]))
      fail_model("Gaussian " + std::to_string(i / per) + ": " + name + " holds a non-finite value");
}

}  // namespace

void GaussianModel::validate() const {
  if (sh_degree < 0 || sh_degree > 3) fail_model("SH degree " + std::to_string(sh_degree) + " is outside 0..3");
  const std::size_t n = size();
  check_array("positions", positions, 3, n);
  check_array("log_scales", log_scales, 3, n);
  check_array("rotations", rotations, 4, n);
  check_array("opacity_logits", opacity_logits, 1, n);
  check_array("sh_dc", sh_dc, 3, n);
  check_array("sh_rest", sh_rest, kShRestPerGaussian, n);
  for (std::size_t g = 0; g < n; ++g) {
    const float* q = &rotations[4 * g];
    if (q[0] == 0.0f && q[1] == 0.0f && q[2] == 0.0f && q[3] == 0.0f)
      fail_model("Gaussian " + std::to_string(g) + ": rotation quaternion is zero");
  }
}

GaussianModel random_scene(std::uint64_t seed, std::size_t n, int sh_degree, const RandomSceneOptions& o) {
  if (sh_degree < 0 || sh_degree > 3) throw Error("random_scene: SH degree must lie in 0..3");
  Rng rng = Rng::sequence(seed);
  GaussianModel m;
  m.sh_degree = sh_degree;
  m.resize(n);
  const Eigen::Matrix3d world_from_cam = o.camera.R.transpose();
  const int rest_k = sh_rest_per_channel(sh_degree);
  for (std::size_t g = 0; g < n; ++g) {
    // Pick the case first so every Gaussian draws the same number of values per case.
    const double u = rng.uniform();
    enum { ordinary, behind, large, small, flat, border, faint } kind = ordinary;
    double edge = o.behind_fraction;
    if (u < edge) kind = behind;
    else if (u < (edge += o.large_fraction)) kind = large;
    else if (u < (edge += o.small_fraction)) kind = small;
    else if (u < (edge += o.flat_fraction)) kind = flat;
    else if (u < (edge += o.border_fraction)) kind = border;
    else if (u < (edge += o.faint_fraction)) kind = faint;

    double z = rng.uniform(o.depth_min, o.depth_max);
    double sx = rng.uniform(-o.tan_half_x, o.tan_half_x);
    double sy = rng.uniform(-o.tan_half_y, o.tan_half_y);
    if (kind == behind) z = rng.uniform(-3.0, 0.15);
    if (kind == border) {
      if (rng.next() & 1) sx = rng.sign() * o.tan_half_x * rng.uniform(0.9, 1.1);
      else sy = rng.sign() * o.tan_half_y * rng.uniform(0.9, 1.1);
    }
    // Behind the camera |z| may be tiny; spread x, y with the depth magnitude instead.
    const double zs = kind == behind ? std::max(std::abs(z), 0.5) : z;
    const Eigen::Vector3d p_cam(sx * zs, sy * zs, z);
    const Eigen::Vector3d p = world_from_cam * (p_cam - o.camera.t);
    for (int a = 0; a < 3; ++a) m.positions[3 * g + a] = static_cast<float>(p[a]);

    for (int a = 0; a < 3; ++a) {
      double s = o.log_scale_mean + o.log_scale_stddev * rng.normal();
      if (kind == large) s = rng.uniform(-0.7, 0.7);
      if (kind == small) s = rng.uniform(-10.0, -7.0);
      m.log_scales[3 * g + a] = static_cast<float>(s);
    }
    if (kind == flat) m.log_scales[3 * g + rng.next() % 3] = -20.0f;

    Eigen::Vector4d q(rng.normal(), rng.normal(), rng.normal(), rng.normal());
    if (q.norm() < 1e-3) q = Eigen::Vector4d(1, 0, 0, 0);
    q *= rng.uniform(0.5, 2.0) / q.norm();
    for (int a = 0; a < 4; ++a) m.rotations[4 * g + a] = static_cast<float>(q[a]);

    const double logit = rng.uniform(-2.0, 5.0);
    m.opacity_logits[g] = static_cast<float>(kind == faint ? -7.0 + (logit + 2.0) * 4.0 / 7.0 : logit);
    for (int c = 0; c < 3; ++c) m.sh_dc[3 * g + c] = static_cast<float>(rng.uniform(-1.5, 1.5));
    for (int c = 0; c < 3; ++c)
      for (int k = 1; k <= rest_k; ++k) m.rest(g, c, k) = static_cast<float>(0.15 * rng.normal());
  }
  return m;
}

}  // namespace splatpose::splat
