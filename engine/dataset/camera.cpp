#include "engine/dataset/camera.hpp"

#include <algorithm>
#include <cmath>

namespace splatpose {

Intrinsics Intrinsics::from_fov_x(double camera_angle_x, int width, int height) {
  Intrinsics k;
  k.width = width;
  k.height = height;
  k.fx = k.fy = 0.5 * width / std::tan(0.5 * camera_angle_x);
  k.cx = 0.5 * width;
  k.cy = 0.5 * height;
  return k;
}

Intrinsics Intrinsics::scaled_to(int new_width, int new_height) const {
  Intrinsics k = *this;
  double sx = double(new_width) / width, sy = double(new_height) / height;
  k.width = new_width;
  k.height = new_height;
  k.fx *= sx;
  k.cx *= sx;
  k.fy *= sy;
  k.cy *= sy;
  return k;
}

Eigen::Matrix4d Pose::matrix() const {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.topLeftCorner<3, 3>() = R;
  m.topRightCorner<3, 1>() = t;
  return m;
}

static const Eigen::Matrix3d kFlipYZ = Eigen::Vector3d(1, -1, -1).asDiagonal();

Pose pose_from_blender_c2w(const Eigen::Matrix4d& c2w) {
  // OpenCV camera-to-world has the same centre and the camera's y, z axes negated.
  Eigen::Matrix3d r_c2w = c2w.topLeftCorner<3, 3>() * kFlipYZ;
  Pose p;
  p.R = r_c2w.transpose();
  p.t = -p.R * c2w.topRightCorner<3, 1>();
  return p;
}

Eigen::Matrix4d blender_c2w_from_pose(const Pose& cam_from_world) {
  Eigen::Matrix4d c2w = Eigen::Matrix4d::Identity();
  c2w.topLeftCorner<3, 3>() = cam_from_world.R.transpose() * kFlipYZ;
  c2w.topRightCorner<3, 1>() = cam_from_world.center();
  return c2w;
}

double rotation_error_deg(const Pose& a, const Pose& b) {
  Eigen::Matrix3d d = a.R * b.R.transpose();
  double c = std::clamp((d.trace() - 1.0) / 2.0, -1.0, 1.0);
  return std::acos(c) * 180.0 / M_PI;
}

double centre_error_pct(const Pose& estimate, const Pose& truth) {
  return 100.0 * (estimate.center() - truth.center()).norm() / truth.center().norm();
}

}  // namespace splatpose
