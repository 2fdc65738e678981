#pragma once
// Lens distortion as OpenCV and nerfstudio write it (transforms.json's k1 k2 k3 p1 p2), and
// the pinhole image splatpose works with. Everything inside (SfM, 3DGS, localisation,
// scoring) is pinhole: images are undistorted once, where they are read, onto the same
// intrinsics.
#include <string>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/image.hpp"

namespace splatpose {

struct Distortion {
  double k1 = 0, k2 = 0, k3 = 0;  // radial
  double p1 = 0, p2 = 0;          // tangential
  bool any() const { return k1 != 0 || k2 != 0 || k3 != 0 || p1 != 0 || p2 != 0; }
  bool operator==(const Distortion&) const = default;
};

// Where the lens puts the pinhole point (x, y) in normalised coordinates (OpenCV's model).
Eigen::Vector2d distort(const Distortion& d, const Eigen::Vector2d& xy);

// Why `d` cannot be undone over camera `k`'s image, in words, or empty: the radial map
// must grow out to the image's farthest corner (else two rays land on one pixel) and the
// tangential terms stay small beside it.
std::string distortion_problem(const Distortion& d, const Intrinsics& k);

// The pinhole image of camera `k` (the same intrinsics, at in's size) from `in`, which the
// lens `d` made: each output pixel samples `in` where the lens put its ray, bilinearly
// (nearest for masks), clamped at the border.
Image undistort(const Image& in, const Intrinsics& k, const Distortion& d, bool nearest = false);

// A query photo of the camera `k` (at any size of its aspect ratio) as the pinhole image:
// undistorted with `k` scaled to its size; unchanged when `d` is none.
Image pinhole_image(const Image& in, const Intrinsics& k, const Distortion& d);

}  // namespace splatpose
