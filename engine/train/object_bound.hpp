#pragma once
// Where the part is, from the reference cameras alone: they look at it, so it lies where
// their optical axes pass closest and it fits in their frames. Nothing here assumes that
// the cameras surround the part: a full sphere, an upper hemisphere (a turntable seen from
// above) and a one-sided arc are bounded alike.
#include <cstddef>
#include <vector>

#include <Eigen/Core>

#include "engine/dataset/camera.hpp"

namespace splatpose::train {

struct BoundCamera {
  Pose cam_from_world;
  Intrinsics camera;
};

struct ObjectBound {
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  // The sphere around `center` that the median reference frame holds whole: the part's
  // size as the photographer framed it.
  double radius = 0;
};

// The centre is the least-squares point nearest to every optical axis. When the axes are
// (nearly) parallel that point is undefined, and the coordinate-wise median of `points`
// (SfM points) takes its place. Throws splatpose::Error when neither gives a centre in
// front of the cameras.
ObjectBound bound_object(const std::vector<BoundCamera>& cameras, const std::vector<Eigen::Vector3f>& points = {});

// Indices of the points that at least half of the cameras frame (in front of the camera,
// inside its image). What the references show is what they look at; a point that most of
// them do not frame was triangulated from a wrong match or lies far from the part.
std::vector<std::size_t> points_framed_by_most(const std::vector<BoundCamera>& cameras,
                                               const std::vector<Eigen::Vector3f>& points);

}  // namespace splatpose::train
