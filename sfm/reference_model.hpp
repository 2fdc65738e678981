#pragma once
// The SfM stage: a sparse model of the object from its reference views with their *known*
// poses (no SfM from scratch). OpenCV SIFT on every view, matching of the k most similar
// reference pairs (from the known poses), COLMAP geometric verification and
// `point_triangulator` with every pose held fixed. See sfm/README.md.
#include <Eigen/Core>
#include <atomic>
#include <filesystem>
#include <string>
#include <vector>

#include "engine/dataset/madsim.hpp"

namespace splatpose::sfm {

struct SfmOptions {
  int pairs_per_view = 15;          // k most similar references per view, from the known poses
  int max_features = 4000;          // per image
  std::string colmap = "colmap";    // binary (PATH lookup); missing -> Error naming it and "apt install colmap"
  int threads = 2;
  // Beyond the contract:
  float ratio = 0.8f;               // Lowe's ratio test
  double epipolar_px = 4.0;         // matches farther from the known-pose epipolar line are dropped
  std::size_t min_points = 50;      // fewer triangulated points -> Error
  int colmap_timeout_s = 900;       // per COLMAP command
  // Set (e.g. by SIGINT): SfM stops at its next check (per image, per pair, or while a
  // COLMAP command runs) and throws Error. Nothing of it is kept to resume from.
  const std::atomic<bool>* stop = nullptr;
};

struct SfmReport {
  std::size_t points = 0;
  double mean_reprojection_px = 0;  // over all observations
  double mean_track_length = 0;
  double extract_ms = 0, match_ms = 0, triangulate_ms = 0, total_ms = 0;
  // Beyond the contract:
  std::size_t references = 0, pairs = 0, verified_pairs = 0, matches = 0, verified_matches = 0;
  double mean_keypoints = 0;
  double verify_ms = 0;             // COLMAP's share of match_ms
};

// Builds the reference model under `sparse_dir` (made in a sibling temporary folder and
// renamed into place when complete; an earlier model there is replaced). It holds everything
// SfM and localisation need:
//   database.db                COLMAP database (camera 1, images 1..N in reference order,
//                              keypoints, descriptors, matches, verified two-view geometries)
//   model/{cameras,images,points3D}.txt   COLMAP text model (known poses, OpenCV axes,
//                              points coloured from the images)
//   references.bin             localisation index (poses, global descriptors, triangulated
//                              keypoints and their descriptors, point coordinates)
//   pairs.txt, report.json, colmap.log
// Images are decoded with load_rgb at the object's load size (`object.intrinsics` is already at
// that size). Throws Error for a missing COLMAP binary (naming it and how to install it), a
// failing COLMAP command (with its last lines), too few points, or bad input.
// Where build_reference_model keeps COLMAP's log while it runs: beside `sparse_dir`, so that
// it outlives a failure that names it (the finished model takes it in as colmap.log).
std::filesystem::path colmap_log_path(const std::filesystem::path& sparse_dir);

SfmReport build_reference_model(const MadSimObject& object, const std::vector<int>& reference_indices,
                                const std::filesystem::path& sparse_dir, const SfmOptions& options = {});

struct SparsePoints {
  std::vector<Eigen::Vector3f> xyz;
  std::vector<Eigen::Vector3f> rgb;  // [0, 1]
};
// The triangulated points of sparse_dir/model/points3D.txt (any COLMAP text model dir works too:
// sparse_dir/points3D.txt is read when sparse_dir/model/ is absent).
SparsePoints read_sparse_points(const std::filesystem::path& sparse_dir);

}  // namespace splatpose::sfm
