#pragma once
// Internal to sfm/: what localisation needs from the reference model, in one binary file
// (sparse_dir/references.bin): the camera, the triangulated points, and per reference view
// its pose, global descriptor and triangulated keypoints with their descriptors.
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "engine/dataset/camera.hpp"

namespace splatpose::sfm {

struct IndexedReference {
  std::string name;
  int image_id = 0;                        // COLMAP image id in database.db and model/
  Pose cam_from_world;
  std::vector<float> global;               // kThumbSize floats
  std::vector<Eigen::Vector2f> xy;         // triangulated keypoints only, continuous coordinates
  std::vector<std::int32_t> keypoint;      // their index among the image's keypoints in the database
  std::vector<std::int32_t> point;         // their 3D point (index into ReferenceIndex::xyz)
  cv::Mat descriptors;                     // rows x 128, CV_8U (RootSIFT, as in the database)
};

struct ReferenceIndex {
  Intrinsics intrinsics;
  int max_features = 0;
  std::vector<Eigen::Vector3d> xyz;        // triangulated points
  std::vector<std::int64_t> point_ids;     // their POINT3D_ID in model/points3D.txt
  std::vector<IndexedReference> references;
};

inline constexpr const char* kIndexFile = "references.bin";

void write_index(const std::filesystem::path& file, const ReferenceIndex& index);  // atomic
ReferenceIndex read_index(const std::filesystem::path& file);  // Error "<file>: ..." if missing/corrupt

}  // namespace splatpose::sfm
