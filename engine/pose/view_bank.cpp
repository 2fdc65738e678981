#include "engine/pose/view_bank.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <numeric>

#include "engine/core/error.hpp"
#include "engine/core/stopwatch.hpp"

namespace splatpose::pose {

static Eigen::Vector3d direction(const Pose& p, const Eigen::Vector3d& centre) {
  return (p.center() - centre).normalized();
}

static double angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::clamp(a.dot(b), -1.0, 1.0));
}

std::vector<Pose> virtual_view_poses(const std::vector<Pose>& references, const Eigen::Vector3d& centre,
                                     const ViewBankOptions& options) {
  if (references.empty()) throw Error("a view bank needs at least one reference pose");
  std::vector<Eigen::Vector3d> dirs;
  for (const Pose& p : references) dirs.push_back(direction(p, centre));
  // How far the rig's views are apart: the largest angle from a reference to its nearest
  // neighbour (a rig with a hole, where a view failed or was never taken, keeps it covered).
  double widest_gap = 0;
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    double g = M_PI;
    for (std::size_t j = 0; j < dirs.size(); ++j)
      if (j != i) g = std::min(g, angle(dirs[i], dirs[j]));
    widest_gap = std::max(widest_gap, g);
  }
  const double spacing = options.spacing_deg * M_PI / 180.0;
  // At least the spacing (references all from one side still get views around them), at
  // most a quarter turn (one reference does not stand for the far side of the part).
  const double reach = std::clamp(options.reach * widest_gap, spacing, M_PI / 2);

  const int n = std::max(1, int(std::ceil(4 * M_PI / (spacing * spacing))));
  const double golden = M_PI * (3.0 - std::sqrt(5.0));
  std::vector<Pose> out;
  for (int i = 0; i < n; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / n, r = std::sqrt(1.0 - z * z);
    const Eigen::Vector3d v(r * std::cos(golden * i), r * std::sin(golden * i), z);
    std::size_t nearest = 0;
    for (std::size_t j = 1; j < dirs.size(); ++j)
      if (dirs[j].dot(v) > dirs[nearest].dot(v)) nearest = j;
    if (angle(dirs[nearest], v) > reach) continue;
    // Orbit the nearest reference onto v about the centre: world points turn by `turn`,
    // the camera with them.
    const Eigen::Matrix3d turn = Eigen::Quaterniond::FromTwoVectors(dirs[nearest], v).toRotationMatrix();
    const Pose& ref = references[nearest];
    Pose p;
    p.R = ref.R * turn.transpose();
    const Eigen::Vector3d c = centre + turn * (ref.center() - centre);
    p.t = -p.R * c;
    out.push_back(p);
  }
  return out;
}

std::vector<float> view_thumbnail(const Image& rgb, int width, int height) {
  if (rgb.channels != 3) throw Error("view_thumbnail needs an RGB image");
  const Image small = resize_image(rgb, width, height);
  std::vector<float> t(small.pixels.begin(), small.pixels.end());
  const double mean = std::accumulate(t.begin(), t.end(), 0.0) / double(t.size());
  double norm2 = 0;
  for (float& x : t) {
    x = float(x - mean);
    norm2 += double(x) * x;
  }
  // A flat image matches nothing (all zeros, correlation 0) rather than dividing by zero.
  const float s = norm2 > 1e-12 ? float(1.0 / std::sqrt(norm2)) : 0.0f;
  for (float& x : t) x *= s;
  return t;
}

ViewBank::ViewBank(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                   std::pair<int, int> render_size, const std::vector<Pose>& references, const Eigen::Vector3d& centre,
                   const ViewBankOptions& options)
    : poses_(virtual_view_poses(references, centre, options)),
      render_w_(render_size.first),
      render_h_(render_size.second) {
  const auto t0 = Clock::now();
  const double s = double(options.thumb_side) / std::max(render_w_, render_h_);
  thumb_w_ = std::max(1, int(std::lround(render_w_ * s)));
  thumb_h_ = std::max(1, int(std::lround(render_h_ * s)));
  const Intrinsics small = camera.scaled_to(render_w_, render_h_);
  thumbs_.reserve(poses_.size());
  for (const Pose& p : poses_) thumbs_.push_back(view_thumbnail(renderer.render(model, small, p).rgb, thumb_w_, thumb_h_));
  build_ms_ = ms_since(t0);
}

std::vector<Pose> ViewBank::nearest(const Image& query, std::size_t k) const {
  // The query as the renders were made: at the render size, then the thumbnail's.
  const std::vector<float> q = view_thumbnail(resize_image(query, render_w_, render_h_), thumb_w_, thumb_h_);
  std::vector<float> score(poses_.size());
  for (std::size_t i = 0; i < poses_.size(); ++i)
    score[i] = std::inner_product(q.begin(), q.end(), thumbs_[i].begin(), 0.0f);
  std::vector<std::size_t> order(poses_.size());
  std::iota(order.begin(), order.end(), std::size_t(0));
  k = std::min(k, order.size());
  // Ties (identical thumbnails) keep the bank's order, so a query ranks the same every time.
  std::partial_sort(order.begin(), order.begin() + std::ptrdiff_t(k), order.end(),
                    [&](std::size_t a, std::size_t b) { return score[a] > score[b] || (score[a] == score[b] && a < b); });
  std::vector<Pose> out;
  for (std::size_t i = 0; i < k; ++i) out.push_back(poses_[order[i]]);
  return out;
}

}  // namespace splatpose::pose
