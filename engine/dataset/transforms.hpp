#pragma once
// transforms.json (NeRF-synthetic / MAD-Sim schema): camera_angle_x, optional w/h, and
// frames of {file_path, transform_matrix (Blender camera-to-world)}. The camera may instead
// be given in pixels as nerfstudio and instant-ngp write it: fl_x, fl_y, cx, cy, at the
// top level or repeated per frame (then the same in every frame: one camera), with OpenCV's
// lens distortion k1 k2 k3 p1 p2 beside it.
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/distortion.hpp"

namespace splatpose {

struct TransformsFrame {
  std::string file_path;       // as written in the file, relative to the file's folder
  Eigen::Matrix4d c2w_blender;  // Blender/OpenGL camera-to-world
  Pose pose() const { return pose_from_blender_c2w(c2w_blender); }
};

// A pinhole camera in pixels at the images' size (nerfstudio's fl_x, fl_y, cx, cy).
struct PixelCamera {
  double fx = 0, fy = 0;
  std::optional<double> cx, cy;  // absent: the image centre
};

struct Transforms {
  double camera_angle_x = 0;          // 0 when `pixels` gives the camera
  std::optional<PixelCamera> pixels;  // fl_x ...: takes the place of camera_angle_x
  std::optional<int> width, height;  // "w", "h" when present
  Distortion distortion;             // k1 k2 k3 p1 p2 (OpenCV's), top level or the same in every frame
  std::vector<TransformsFrame> frames;
};

// The camera at the images' size (width x height): from fl_x ... when given, else from
// camera_angle_x with the principal point at the centre.
Intrinsics camera_of(const Transforms& transforms, int width, int height);

// Throws Error("<path>: <problem>") on missing file, bad JSON, missing or ill-typed fields.
Transforms read_transforms(const std::filesystem::path& path);
// Written atomically.
void write_transforms(const std::filesystem::path& path, const Transforms& transforms);

}  // namespace splatpose
