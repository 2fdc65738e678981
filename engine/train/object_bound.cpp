#include "engine/train/object_bound.hpp"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>

#include "engine/core/error.hpp"

namespace splatpose::train {
namespace {

Eigen::Vector3d optical_axis(const Pose& p) { return p.R.row(2).transpose(); }  // camera +z in world

// Half the narrower field of view, measured from the principal point to the nearest edge.
double half_view_angle(const Intrinsics& K) {
  const double x = std::min(K.cx, K.width - K.cx) / K.fx, y = std::min(K.cy, K.height - K.cy) / K.fy;
  return std::atan(std::max(0.0, std::min(x, y)));
}

double median(std::vector<double> v) {
  const auto mid = v.begin() + std::ptrdiff_t(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

bool frames(const BoundCamera& c, const Eigen::Vector3d& x) {
  const Eigen::Vector3d p = c.cam_from_world.R * x + c.cam_from_world.t;
  if (!(p.z() > 0)) return false;
  const double u = c.camera.fx * p.x() / p.z() + c.camera.cx, v = c.camera.fy * p.y() / p.z() + c.camera.cy;
  return u >= 0 && u <= c.camera.width && v >= 0 && v <= c.camera.height;
}

}  // namespace

ObjectBound bound_object(const std::vector<BoundCamera>& cameras, const std::vector<Eigen::Vector3f>& points) {
  if (cameras.empty()) throw Error("object bound: no reference cameras");
  // Sum over cameras of the projector orthogonal to the axis: its null space is the common
  // direction of parallel axes, so its smallest eigenvalue says whether the axes converge.
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (const BoundCamera& c : cameras) {
    const Eigen::Vector3d d = optical_axis(c.cam_from_world);
    const Eigen::Matrix3d P = Eigen::Matrix3d::Identity() - d * d.transpose();
    A += P;
    b += P * c.cam_from_world.center();
  }
  A /= double(cameras.size());
  b /= double(cameras.size());
  // sin^2 of the axes' spread: below ~3 degrees the crossing point is too ill-conditioned.
  constexpr double kMinSpread = 3e-3;
  ObjectBound bound;
  const double spread = Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d>(A, Eigen::EigenvaluesOnly).eigenvalues()(0);
  if (spread > kMinSpread) {
    bound.center = A.ldlt().solve(b);
  } else if (!points.empty()) {
    for (int k = 0; k < 3; ++k) {
      std::vector<double> coord;
      for (const auto& p : points) coord.push_back(p[k]);
      bound.center[k] = median(coord);
    }
  } else {
    throw Error("object bound: the reference cameras all look the same way and there are no SfM points to "
                "say how far away the part is");
  }
  std::vector<double> radii;
  for (const BoundCamera& c : cameras) {
    const Eigen::Vector3d to = bound.center - c.cam_from_world.center();
    const double depth = to.dot(optical_axis(c.cam_from_world));
    if (depth > 0) radii.push_back(to.norm() * std::sin(half_view_angle(c.camera)));
  }
  if (radii.size() * 2 < cameras.size())
    throw Error("object bound: the point the reference cameras look at lies behind most of them");
  bound.radius = median(radii);
  if (!(bound.radius > 0) || !bound.center.allFinite()) throw Error("object bound: the reference cameras frame nothing");
  return bound;
}

std::vector<std::size_t> points_framed_by_most(const std::vector<BoundCamera>& cameras,
                                               const std::vector<Eigen::Vector3f>& points) {
  std::vector<std::size_t> kept;
  for (std::size_t i = 0; i < points.size(); ++i) {
    const Eigen::Vector3d x = points[i].cast<double>();
    std::size_t n = 0;
    for (const BoundCamera& c : cameras) n += frames(c, x);
    if (2 * n >= cameras.size()) kept.push_back(i);
  }
  return kept;
}

}  // namespace splatpose::train
