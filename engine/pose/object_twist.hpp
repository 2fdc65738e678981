#pragma once
// The small camera motions photometric refinement steps along, and the gradient of an
// image loss with respect to them, from the renderer's per-Gaussian gradients.
//
// A step xi = (w, v) moves the object in the camera's frame: a rotation by the axis-angle
// w about the object's centre, then a translation of `scale` * v (scale: the centre's
// distance from the camera, so both halves are unitless). For a part seen from an unknown
// side, rotating about the part (an orbit) rather than about the camera's own centre keeps
// the two halves nearly independent, which is what lets a first-order optimiser converge
// from a view tens of degrees away.
#include <Eigen/Core>
#include <span>

#include "engine/dataset/camera.hpp"

namespace splatpose::pose {

using Vector6d = Eigen::Matrix<double, 6, 1>;  // (w, v)

struct ObjectFrame {
  Eigen::Vector3d centre_world = Eigen::Vector3d::Zero();  // the point rotations turn about
  double scale = 1;                                        // translation unit
};

// The per-axis median of the positions (3N floats): the point a model's part turns about.
Eigen::Vector3d object_centre(std::span<const float> positions);
// The frame about `centre` seen from `pose`: its camera distance (at least 1e-6) as the scale.
ObjectFrame object_frame(const Pose& pose, const Eigen::Vector3d& centre);

// The pose after step xi: x_cam' = Exp(w) (x_cam - c) + c + scale v, c = the centre in the
// camera frame.
Pose apply_twist(const Pose& pose, const ObjectFrame& frame, const Vector6d& xi);

// dL/dxi at xi = 0, given dL/d(world position) (3N) and dL/d(stored quaternion w x y z,
// unnormalised) (4N) of the Gaussians at positions (3N) and rotations (4N): moving the
// camera by xi is moving every Gaussian by the inverse motion, positions and orientations
// alike. Exact for SH degree 0; above it, the view direction's change is counted as the
// Gaussian's move, not the camera's (a second-order difference near the optimum).
Vector6d twist_gradient(const Pose& pose, const ObjectFrame& frame, std::span<const float> positions,
                        std::span<const float> rotations, std::span<const float> grad_positions,
                        std::span<const float> grad_rotations);

}  // namespace splatpose::pose
