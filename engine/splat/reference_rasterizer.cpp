#include "engine/splat/reference_rasterizer.hpp"

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cmath>
#include <functional>
#include <limits>
#include <numeric>
#include <thread>

#include <Eigen/Geometry>

#include "engine/core/error.hpp"

namespace splatpose::splat {

namespace {

constexpr double kC0 = kShC0;
constexpr double kC1 = 0.4886025119029199;
constexpr double kC2[5] = {1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792,
                           0.5462742152960396};
constexpr double kC3[7] = {-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
                           -0.4570457994644658, 1.445305721320277, -0.5900435899266435};

// Runs body(i) for i in [0, n) on all hardware threads, handing out indices in order.
void parallel_for(std::size_t n, const std::function<void(std::size_t)>& body) {
  const std::size_t threads = std::min<std::size_t>(std::max(1u, std::thread::hardware_concurrency()), n);
  if (threads <= 1) {
    for (std::size_t i = 0; i < n; ++i) body(i);
    return;
  }
  std::atomic<std::size_t> next{0};
  auto worker = [&] {
    for (std::size_t i; (i = next.fetch_add(1)) < n;) body(i);
  };
  std::vector<std::thread> pool;
  for (std::size_t t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
}

void check_inputs(const GaussianModel& model, const Intrinsics& k, const RenderSettings& s) {
  model.validate();
  if (k.width <= 0 || k.height <= 0)
    throw Error("reference renderer: image size " + std::to_string(k.width) + "x" + std::to_string(k.height) + " is not positive");
  if (!(k.fx > 0) || !(k.fy > 0)) throw Error("reference renderer: focal lengths must be positive");
  if (s.tile < 1) throw Error("reference renderer: tile size must be at least 1");
  if (!(s.near >= 0) || !std::isfinite(s.near)) throw Error("reference renderer: the near plane must be finite and >= 0");
  if (model.size() > std::numeric_limits<std::uint32_t>::max()) throw Error("reference renderer: more than 2^32 Gaussians");
}

// getRect's int((v) / tile) then clamp to [0, grid]. v is clamped first only so that the
// conversion of a huge value is defined; the result after the clamp is the same.
int tile_bound(double v, int tile, int grid) {
  double q = v / tile;
  if (!(q > -1.0)) q = -1.0;  // also NaN (inf - inf with near = 0): an empty rectangle
  if (!(q < grid + 1.0)) q = grid + 1.0;
  return std::min(grid, std::max(0, static_cast<int>(q)));
}

// The tile holding coordinate v, clamped to [-1, grid] (NaN: -1).
int tile_floor(double v, int tile, int grid) {
  const double q = std::floor(v / tile);
  if (!(q > -1.0)) return -1;
  return q < grid ? static_cast<int>(q) : grid;
}

}  // namespace

Eigen::Vector3d eval_sh_reference(const GaussianModel& m, std::size_t g, const Eigen::Vector3d& dir) {
  Eigen::Vector3d result;
  for (int c = 0; c < 3; ++c) {
    auto sh = [&](int k) -> double { return k == 0 ? m.sh_dc[3 * g + c] : m.rest(g, c, k); };
    double r = kC0 * sh(0);
    if (m.sh_degree > 0) {
      const double x = dir.x(), y = dir.y(), z = dir.z();
      r = r - kC1 * y * sh(1) + kC1 * z * sh(2) - kC1 * x * sh(3);
      if (m.sh_degree > 1) {
        const double xx = x * x, yy = y * y, zz = z * z, xy = x * y, yz = y * z, xz = x * z;
        r = r + kC2[0] * xy * sh(4) + kC2[1] * yz * sh(5) + kC2[2] * (2.0 * zz - xx - yy) * sh(6) +
            kC2[3] * xz * sh(7) + kC2[4] * (xx - yy) * sh(8);
        if (m.sh_degree > 2) {
          r = r + kC3[0] * y * (3.0 * xx - yy) * sh(9) + kC3[1] * xy * z * sh(10) +
              kC3[2] * y * (4.0 * zz - xx - yy) * sh(11) + kC3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy) * sh(12) +
              kC3[4] * x * (4.0 * zz - xx - yy) * sh(13) + kC3[5] * z * (xx - yy) * sh(14) +
              kC3[6] * x * (xx - 3.0 * yy) * sh(15);
        }
      }
    }
    result[c] = r;
  }
  return result;
}

ProjectedGaussian project_reference(const GaussianModel& m, std::size_t g, const Intrinsics& k, const Pose& cw,
                                    const RenderSettings& s) {
  ProjectedGaussian out;
  const Eigen::Vector3d p(m.positions[3 * g], m.positions[3 * g + 1], m.positions[3 * g + 2]);

  // Colour and opacity first: they do not depend on visibility, and tests compare them.
  out.opacity = 1.0 / (1.0 + std::exp(-static_cast<double>(m.opacity_logits[g])));
  Eigen::Vector3d dir = p - cw.center();
  const double len = dir.norm();
  dir = len > 0 ? Eigen::Vector3d(dir / len) : Eigen::Vector3d::Zero();
  out.colour = (eval_sh_reference(m, g, dir).array() + 0.5).max(0.0).matrix();

  out.p_cam = cw.R * p + cw.t;
  out.depth = out.p_cam.z();
  if (!(out.depth > s.near)) {
    out.cull = Cull::near_plane;
    return out;
  }

  Eigen::Quaterniond q(m.rotations[4 * g], m.rotations[4 * g + 1], m.rotations[4 * g + 2], m.rotations[4 * g + 3]);
  q.normalize();
  const Eigen::Matrix3d R = q.toRotationMatrix();
  const Eigen::Vector3d scale(std::exp(static_cast<double>(m.log_scales[3 * g])),
                              std::exp(static_cast<double>(m.log_scales[3 * g + 1])),
                              std::exp(static_cast<double>(m.log_scales[3 * g + 2])));
  const Eigen::Matrix3d RS = R * scale.asDiagonal();
  const Eigen::Matrix3d sigma = RS * RS.transpose();

  const double x = out.p_cam.x(), y = out.p_cam.y(), z = out.p_cam.z();
  const double limx = 1.3 * (k.width / (2.0 * k.fx));
  const double limy = 1.3 * (k.height / (2.0 * k.fy));
  const double tx = std::clamp(x / z, -limx, limx) * z;
  const double ty = std::clamp(y / z, -limy, limy) * z;
  Eigen::Matrix<double, 2, 3> J;
  J << k.fx / z, 0, -k.fx * tx / (z * z), 0, k.fy / z, -k.fy * ty / (z * z);
  const Eigen::Matrix<double, 2, 3> T = J * cw.R;
  const Eigen::Matrix2d cov = T * sigma * T.transpose();
  const double a = cov(0, 0) + 0.3, b = cov(0, 1), c = cov(1, 1) + 0.3;
  out.cov2d = Eigen::Vector3d(a, b, c);
  const double det = a * c - b * b;
  if (!(det > 0)) {
    out.cull = Cull::degenerate;
    return out;
  }
  out.conic = Eigen::Vector3d(c / det, -b / det, a / det);
  out.mean2d = Eigen::Vector2d(k.fx * x / z + k.cx - 0.5, k.fy * y / z + k.cy - 0.5);

  const double mid = 0.5 * (a + c);
  const double lambda_max = mid + std::sqrt(std::max(0.1, mid * mid - det));
  const double radius = std::ceil(3.0 * std::sqrt(lambda_max));
  out.radius = static_cast<int>(std::min(radius, static_cast<double>(1 << 30)));

  const int gx = (k.width + s.tile - 1) / s.tile, gy = (k.height + s.tile - 1) / s.tile;
  out.rect_min = Eigen::Vector2i(tile_bound(out.mean2d.x() - radius, s.tile, gx),
                                 tile_bound(out.mean2d.y() - radius, s.tile, gy));
  out.rect_max = Eigen::Vector2i(tile_bound(out.mean2d.x() + radius + s.tile - 1, s.tile, gx),
                                 tile_bound(out.mean2d.y() + radius + s.tile - 1, s.tile, gy));

  if (out.rect_max.x() <= out.rect_min.x() || out.rect_max.y() <= out.rect_min.y()) {
    out.cull = Cull::off_screen;
    return out;
  }

  // No pixel reaches the alpha cut (opacity exp(power) >= 1/255) beyond Mahalanobis
  // distance sqrt(2 ln(255 opacity)): none at all below opacity 1/255, and otherwise none
  // outside the box around that ellipse, +-reach sqrt(a) by +-reach sqrt(c). The
  // rectangle keeps only the tiles of 3DGS's that the box touches.
  if (255.0 * out.opacity < 1.0) {
    out.cull = Cull::transparent;
    return out;
  }
  const double reach = std::sqrt(2.0 * std::log(255.0 * out.opacity));
  out.extent = kExtentMargin * reach * Eigen::Vector2d(std::sqrt(a), std::sqrt(c));
  for (int axis = 0; axis < 2; ++axis) {
    const int grid = axis == 0 ? gx : gy;
    out.rect_min[axis] = std::max(out.rect_min[axis], tile_floor(out.mean2d[axis] - out.extent[axis], s.tile, grid));
    out.rect_max[axis] = std::min(out.rect_max[axis], tile_floor(out.mean2d[axis] + out.extent[axis], s.tile, grid) + 1);
  }
  if (out.rect_max.x() <= out.rect_min.x() || out.rect_max.y() <= out.rect_min.y()) {
    out.cull = Cull::transparent;
    return out;
  }
  out.visible = true;
  return out;
}

std::vector<ProjectedGaussian> project_all_reference(const GaussianModel& m, const Intrinsics& k, const Pose& cw,
                                                     const RenderSettings& s) {
  check_inputs(m, k, s);
  std::vector<ProjectedGaussian> out(m.size());
  constexpr std::size_t kChunk = 1024;
  parallel_for((m.size() + kChunk - 1) / kChunk, [&](std::size_t chunk) {
    const std::size_t end = std::min(m.size(), (chunk + 1) * kChunk);
    for (std::size_t g = chunk * kChunk; g < end; ++g) out[g] = project_reference(m, g, k, cw, s);
  });
  return out;
}

std::vector<std::size_t> blend_order(const std::vector<ProjectedGaussian>& projected) {
  std::vector<std::size_t> order;
  for (std::size_t g = 0; g < projected.size(); ++g)
    if (projected[g].visible) order.push_back(g);
  std::sort(order.begin(), order.end(), [&](std::size_t l, std::size_t r) {
    if (projected[l].depth != projected[r].depth) return projected[l].depth < projected[r].depth;
    return l < r;
  });
  return order;
}

namespace {

// The pixel loop shared by render_reference and composite_reference_rgb64:
// store(i, j, rgb, T, depth, fingerprint) once per pixel, from several threads (rows in
// turn). `fingerprint` hashes the pixel's decisions: each blended Gaussian, whether its
// alpha hit the 0.99 clamp, and where the pixel stopped (only computed if Fingerprint).
template <bool Fingerprint, class Store>
void composite_pixels(const std::vector<ProjectedGaussian>& projected, const Intrinsics& k, const RenderSettings& s,
                      Store&& store) {
  const auto order = blend_order(projected);

  // Pre-filter by the tile-rectangle rule: candidates[begin[t], begin[t+1]) lists, in blend
  // order, exactly the Gaussians whose rectangle holds tile t. The pixel loop below is then
  // the definition "for every Gaussian in blend order whose rectangle holds the pixel's
  // tile". Flat (count, prefix sum, fill) to stay small for 1 M Gaussians with large ones.
  const int gx = (k.width + s.tile - 1) / s.tile, gy = (k.height + s.tile - 1) / s.tile;
  const std::size_t n_tiles = static_cast<std::size_t>(gx) * gy;
  auto for_each_tile = [&](const ProjectedGaussian& pg, auto&& f) {
    for (int ty = pg.rect_min.y(); ty < pg.rect_max.y(); ++ty)
      for (int tx = pg.rect_min.x(); tx < pg.rect_max.x(); ++tx) f(static_cast<std::size_t>(ty) * gx + tx);
  };
  std::vector<std::size_t> begin(n_tiles + 1, 0);
  for (std::size_t g : order) for_each_tile(projected[g], [&](std::size_t t) { ++begin[t + 1]; });
  std::partial_sum(begin.begin(), begin.end(), begin.begin());
  std::vector<std::uint32_t> candidates(begin.back());
  std::vector<std::size_t> fill(begin.begin(), begin.end() - 1);
  for (std::size_t g : order)
    for_each_tile(projected[g], [&](std::size_t t) { candidates[fill[t]++] = static_cast<std::uint32_t>(g); });

  parallel_for(static_cast<std::size_t>(k.height), [&](std::size_t row) {
    const int j = static_cast<int>(row);
    for (int i = 0; i < k.width; ++i) {
      const std::size_t tile = static_cast<std::size_t>(j / s.tile) * gx + i / s.tile;
      double T = 1.0, D = 0.0;
      Eigen::Vector3d C = Eigen::Vector3d::Zero();
      std::uint64_t hash = 1469598103934665603ull;  // FNV-1a over the decisions
      auto mix = [&](std::uint64_t v) {
        if constexpr (Fingerprint) hash = (hash ^ v) * 1099511628211ull;
      };
      for (std::size_t c = begin[tile]; c < begin[tile + 1]; ++c) {
        const auto& pg = projected[candidates[c]];
        const double dx = pg.mean2d.x() - i, dy = pg.mean2d.y() - j;
        const double power = -0.5 * (pg.conic.x() * dx * dx + pg.conic.z() * dy * dy) - pg.conic.y() * dx * dy;
        if (power > 0) continue;
        const double alpha = std::min(0.99, pg.opacity * std::exp(power));
        if (alpha < 1.0 / 255.0) continue;
        const double test_T = T * (1.0 - alpha);
        if (test_T < 1e-4) {  // this Gaussian is not blended
          mix(~std::uint64_t(0));
          break;
        }
        mix(2 * std::uint64_t(candidates[c]) + (alpha == 0.99 ? 1 : 0));
        C += pg.colour * (alpha * T);
        D += pg.depth * alpha * T;
        T = test_T;
      }
      store(i, j, C + T * s.background, T, D, hash);
    }
  });
}

}  // namespace

RenderResult render_reference(const GaussianModel& m, const Intrinsics& k, const Pose& cw, const RenderSettings& s) {
  const auto projected = project_all_reference(m, k, cw, s);
  RenderResult r{Image(k.width, k.height, 3), Image(k.width, k.height, 1), Image(k.width, k.height, 1)};
  composite_pixels<false>(projected, k, s,
                          [&](int i, int j, const Eigen::Vector3d& rgb, double T, double D, std::uint64_t) {
                            for (int c = 0; c < 3; ++c) r.rgb.at(i, j, c) = static_cast<float>(rgb[c]);
                            r.alpha.at(i, j, 0) = static_cast<float>(1.0 - T);
                            r.depth.at(i, j, 0) = static_cast<float>(D);
                          });
  return r;
}

ReferenceRgb64 composite_reference_rgb64(const std::vector<ProjectedGaussian>& projected, const Intrinsics& k,
                                         const RenderSettings& s) {
  if (k.width <= 0 || k.height <= 0) throw Error("reference renderer: image size is not positive");
  if (s.tile < 1) throw Error("reference renderer: tile size must be at least 1");
  ReferenceRgb64 out;
  out.rgb.assign(std::size_t(k.width) * k.height * 3, 0.0);
  std::vector<std::uint64_t> hashes(std::size_t(k.width) * k.height);
  composite_pixels<true>(projected, k, s,
                         [&](int i, int j, const Eigen::Vector3d& rgb, double, double, std::uint64_t hash) {
                           const std::size_t pix = std::size_t(j) * k.width + i;
                           for (int c = 0; c < 3; ++c) out.rgb[3 * pix + c] = rgb[c];
                           hashes[pix] = hash;
                         });
  out.fingerprint = 1469598103934665603ull;  // combined in pixel order: thread-independent
  for (std::uint64_t h : hashes) out.fingerprint = (out.fingerprint ^ h) * 1099511628211ull;
  return out;
}

ReferenceRgb64 render_reference_rgb64(const GaussianModel& m, const Intrinsics& k, const Pose& cw,
                                      const RenderSettings& s) {
  return composite_reference_rgb64(project_all_reference(m, k, cw, s), k, s);
}

}  // namespace splatpose::splat
