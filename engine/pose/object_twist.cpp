#include "engine/pose/object_twist.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <vector>

#include "engine/core/error.hpp"

namespace splatpose::pose {

Eigen::Vector3d object_centre(std::span<const float> positions) {
  const std::size_t n = positions.size() / 3;
  if (n == 0) throw Error("pose refinement: the model has no Gaussians");
  Eigen::Vector3d c;
  std::vector<float> axis(n);
  for (int a = 0; a < 3; ++a) {
    for (std::size_t i = 0; i < n; ++i) axis[i] = positions[3 * i + a];
    std::nth_element(axis.begin(), axis.begin() + n / 2, axis.end());
    c[a] = axis[n / 2];
  }
  return c;
}

ObjectFrame object_frame(const Pose& pose, const Eigen::Vector3d& centre) {
  return {centre, std::max(1e-6, (pose.R * centre + pose.t).norm())};
}

static Eigen::Matrix3d exp_so3(const Eigen::Vector3d& w) {
  const double angle = w.norm();
  if (angle < 1e-12) return Eigen::Matrix3d::Identity();
  return Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
}

Pose apply_twist(const Pose& pose, const ObjectFrame& frame, const Vector6d& xi) {
  const Eigen::Matrix3d E = exp_so3(xi.head<3>());
  const Eigen::Vector3d c = pose.R * frame.centre_world + pose.t;
  Pose out;
  out.R = E * pose.R;
  out.t = E * (pose.t - c) + c + frame.scale * xi.tail<3>();
  return out;
}

Vector6d twist_gradient(const Pose& pose, const ObjectFrame& frame, std::span<const float> positions,
                        std::span<const float> rotations, std::span<const float> grad_positions,
                        std::span<const float> grad_rotations) {
  const std::size_t n = positions.size() / 3;
  if (rotations.size() != 4 * n || grad_positions.size() != 3 * n || grad_rotations.size() != 4 * n)
    throw Error("pose refinement: gradient buffers do not match the model's size");
  const Eigen::Vector3d c = pose.R * frame.centre_world + pose.t;
  // In the camera frame a Gaussian at x moves by w x (x - c) + scale v; in the world, its
  // orientation turns by R^T w, so its quaternion q = (s, u) becomes (1, R^T w / 2) q.
  Eigen::Vector3d sum_g = Eigen::Vector3d::Zero(), sum_moment = Eigen::Vector3d::Zero();
  Eigen::Vector3d sum_turn = Eigen::Vector3d::Zero();  // world frame
  for (std::size_t i = 0; i < n; ++i) {
    const Eigen::Vector3d gw(grad_positions[3 * i], grad_positions[3 * i + 1], grad_positions[3 * i + 2]);
    const Eigen::Vector3d x(positions[3 * i], positions[3 * i + 1], positions[3 * i + 2]);
    const Eigen::Vector3d g = pose.R * gw;
    sum_g += g;
    sum_moment += (pose.R * x + pose.t - c).cross(g);
    const double s = rotations[4 * i], hs = grad_rotations[4 * i];
    const Eigen::Vector3d u(rotations[4 * i + 1], rotations[4 * i + 2], rotations[4 * i + 3]);
    const Eigen::Vector3d hu(grad_rotations[4 * i + 1], grad_rotations[4 * i + 2], grad_rotations[4 * i + 3]);
    sum_turn += 0.5 * (s * hu - hs * u + u.cross(hu));
  }
  Vector6d out;
  out.head<3>() = sum_moment + pose.R * sum_turn;
  out.tail<3>() = frame.scale * sum_g;
  return out;
}

}  // namespace splatpose::pose
