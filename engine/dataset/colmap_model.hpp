#pragma once
// A COLMAP sparse model as `colmap mapper` or `colmap image_undistorter` writes it, read
// as the references' poses and camera: sparse/0/cameras and images, text (.txt) or binary
// (.bin). The 3D points are not read: train triangulates its own from the known poses.
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/transforms.hpp"

namespace splatpose {

struct ColmapCamera {
  int id = 0;
  std::string model;  // "PINHOLE", "SIMPLE_RADIAL", ...
  int width = 0, height = 0;
  std::vector<double> params;  // in COLMAP's order for the model
};

struct ColmapImage {
  int id = 0;
  int camera_id = 0;
  std::string name;  // relative to the model's image folder
  Pose cam_from_world;
};

struct ColmapModel {
  std::filesystem::path cameras_file;  // cameras.txt or cameras.bin
  std::filesystem::path images_file;   // images.txt or images.bin: the file the poses came from
  std::vector<ColmapCamera> cameras;
  std::vector<ColmapImage> images;  // in the file's order
};

// The folder of `root` that holds a sparse model (sparse/0, then sparse), if any.
std::optional<std::filesystem::path> find_colmap_model(const std::filesystem::path& root);

// Reads cameras and images from `dir`, text when cameras.txt is there, else binary.
// Throws Error("<file>: <problem>") for a missing, truncated or ill-formed file, a
// non-finite or zero quaternion, an image naming an unknown camera.
ColmapModel read_colmap_model(const std::filesystem::path& dir);

// The model as transforms: one pinhole camera in pixels, frames named `image_dir`/name in
// the file's order. Throws Error naming the file for several different cameras and for
// lens distortion (undistort first: `colmap image_undistorter` writes a PINHOLE model).
Transforms transforms_from_colmap(const ColmapModel& model, const std::string& image_dir = "images");

}  // namespace splatpose
