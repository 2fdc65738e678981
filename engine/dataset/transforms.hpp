#pragma once
// transforms.json (NeRF-synthetic / MAD-Sim schema): camera_angle_x, optional w/h, and
// frames of {file_path, transform_matrix (Blender camera-to-world)}.
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "engine/dataset/camera.hpp"

namespace splatpose {

struct TransformsFrame {
  std::string file_path;       // as written in the file, relative to the file's folder
  Eigen::Matrix4d c2w_blender;  // Blender/OpenGL camera-to-world
  Pose pose() const { return pose_from_blender_c2w(c2w_blender); }
};

struct Transforms {
  double camera_angle_x = 0;
  std::optional<int> width, height;  // "w", "h" when present
  std::vector<TransformsFrame> frames;
};

// Throws Error("<path>: <problem>") on missing file, bad JSON, missing or ill-typed fields.
Transforms read_transforms(const std::filesystem::path& path);
// Written atomically.
void write_transforms(const std::filesystem::path& path, const Transforms& transforms);

}  // namespace splatpose
