#pragma once
// Camera conventions, pinned in one place.
//
// Poses in transforms.json are Blender/OpenGL camera-to-world matrices (camera x right,
// y up, looking down -z). Everything inside splatpose uses OpenCV/COLMAP world-to-camera
// (x right, y down, looking down +z). Intrinsics use the continuous convention of
// COLMAP: pixel (i, j) covers [i, i+1) x [j, j+1), its centre is at (i + 0.5, j + 0.5),
// and the principal point of a centred camera is (W/2, H/2).
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace splatpose {

struct Intrinsics {
  int width = 0;
  int height = 0;
  double fx = 0, fy = 0, cx = 0, cy = 0;

  // fx = fy = W / (2 tan(camera_angle_x / 2)), principal point centred.
  static Intrinsics from_fov_x(double camera_angle_x, int width, int height);
  // Same camera seen at another resolution (focal length and centre scale with it).
  Intrinsics scaled_to(int new_width, int new_height) const;
};

// Rigid transform x_cam = R x_world + t.
struct Pose {
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d t = Eigen::Vector3d::Zero();

  Eigen::Vector3d center() const { return -R.transpose() * t; }
  Eigen::Quaterniond quaternion() const { return Eigen::Quaterniond(R); }
  Eigen::Matrix4d matrix() const;
};

// Blender camera-to-world -> OpenCV world-to-camera: flip the camera's y and z axes, invert.
Pose pose_from_blender_c2w(const Eigen::Matrix4d& c2w);
Eigen::Matrix4d blender_c2w_from_pose(const Pose& cam_from_world);

// Rotation angle between two poses' rotations, degrees.
double rotation_error_deg(const Pose& a, const Pose& b);
// Distance between the camera centres of `estimate` and `truth`, in percent of the true
// centre's distance from the world origin (the part's centre in MAD-Sim-style rigs).
double centre_error_pct(const Pose& estimate, const Pose& truth);

}  // namespace splatpose
