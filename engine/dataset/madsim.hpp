#pragma once
// The MAD-Sim object layout (see README "Dataset layout"):
//   OBJ/transforms.json, OBJ/train/good/{i}.png (frame i), OBJ/test/<type>/{n}.png,
//   OBJ/ground_truth/<type>/{n}_mask.png (none for "good").
// NeRF-synthetic folders (transforms_train.json, RGBA images) load through the same reader,
// and so do references posed by a COLMAP sparse model (OBJ/sparse/0, OBJ/images/).
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/distortion.hpp"
#include "engine/dataset/image.hpp"

namespace splatpose {

struct ReferenceView {
  std::string name;                 // path relative to the object root, e.g. "train/good/3.png"
  std::filesystem::path image_path;
  Pose cam_from_world;              // OpenCV axes
};

struct QueryImage {
  std::string name;                 // "test/Burrs/3.png"
  std::string type;                 // "good", "Burrs", ...
  std::filesystem::path image_path;
  std::optional<std::filesystem::path> mask_path;  // absent for good queries
};

struct MadSimObject {
  std::filesystem::path root;
  std::filesystem::path poses_file;  // where the reference poses came from (transforms.json, transforms_train.json)
  std::string object_name;
  Intrinsics intrinsics;            // at the size images are loaded at
  Distortion distortion;            // the lens's; load_rgb and load_mask undo it
  int file_width = 0, file_height = 0;  // size on disk
  std::vector<ReferenceView> references;
  std::vector<QueryImage> queries;  // empty when OBJ/test is absent
};

struct LoadOptions {
  std::optional<int> size;          // resize so the longer side is `size` px
  std::string transforms_file = "transforms.json";
};

// Where `root`'s reference poses come from: `transforms_file`, NeRF-synthetic's
// transforms_train.json, or the folder of a COLMAP sparse model (sparse/0 or sparse, its
// images in images/), in that order; none when it has none of them.
std::optional<std::filesystem::path> poses_source(const std::filesystem::path& root,
                                                  const std::string& transforms_file = "transforms.json");

// Checks the layout and every image header (existence, readability, equal sizes) without
// decoding pixels. Throws Error("<file>: <problem>").
MadSimObject open_madsim(const std::filesystem::path& root, const LoadOptions& options = {});

// The same object loaded at another size (`size` as LoadOptions::size; none = the files').
MadSimObject at_load_size(MadSimObject object, std::optional<int> size);

// Decodes a reference or query image as RGB over white, undistorted, at the object's load size.
Image load_rgb(const MadSimObject& object, const std::filesystem::path& image_path);
// A query's mask file at its own size, undistorted (nearest) as its image is; empty for a
// query without a mask.
Image read_mask(const MadSimObject& object, const QueryImage& query);
// Binary mask (1 where the file is > 0) at the object's load size, nearest-neighbour resize;
// all zeros for a query without a mask.
Image load_mask(const MadSimObject& object, const QueryImage& query);


}  // namespace splatpose
