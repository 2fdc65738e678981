#pragma once
// Query localisation against a reference model made by build_reference_model, two paths
// behind one result type:
//   Localizer::localize      in-process, real-time: global retrieval of the top-k references,
//                            SIFT on the query (a second pass where the first keeps few
//                            inliers), matching to those references' triangulated
//                            keypoints, P3P inside USAC (LO-RANSAC, MSAC score), LM refinement
//                            on the inliers; the top-1 reference pose as fallback.
//   localize_with_colmap     batch: the same features and matches, geometric verification and
//                            `colmap image_registrator` (the reference path).
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/image.hpp"

namespace splatpose::sfm {

struct LocalizerOptions {
  int retrieval_top_k = 15;
  double ransac_px = 12.0;
  std::string method = "inprocess";  // or "colmap"
  std::string colmap = "colmap";
  // Beyond the contract:
  int min_inliers = 15;              // fewer -> fallback (both paths; COLMAP's abs_pose_min_num_inliers)
  float ratio = 0.8f;                // Lowe's ratio test
  int thorough_below_inliers = 40;   // in-process: a first pass keeping fewer -> features again at
                                     // the references' contrast (sfm/features.hpp)
  int colmap_timeout_s = 900;        // per COLMAP command
  std::filesystem::path colmap_log;  // COLMAP path: where its output goes (default: a temporary folder, removed)
};

struct Localization {
  std::string status;                // "pnp" | "refined" | "fallback" | "failed" ("refined": set by
                                     // photometric refinement after this, never by the localiser)
  int inliers = 0;
  Pose cam_from_world;               // OpenCV axes (valid unless failed)
  std::string message;               // why fallback/failed, empty otherwise
  double ms = 0;                     // total; plus per-step (retrieval includes preparing the
                                     // image; the rest add up over feature passes, and matching
                                     // includes waiting for the index built during SIFT):
  double features_ms = 0, retrieval_ms = 0, matching_ms = 0, pnp_ms = 0, refine_ms = 0;
  // Beyond the contract:
  int correspondences = 0;           // 2D-3D candidates given to RANSAC
  int feature_passes = 0;            // in-process: 1, or 2 where the first kept few inliers
  std::string top_reference;         // name of the top-1 retrieved reference
  std::vector<Pose> retrieved;       // the retrieved references' poses, most similar first
  double photometric_ms = 0;         // photometric refinement, where it ran (not here: pose/refiner.hpp)
};

struct ReferenceIndex;
class DescriptorIndex;

class Localizer {
 public:
  // Error "<file>: <problem>" if the model is missing or corrupt.
  explicit Localizer(const std::filesystem::path& sparse_dir, const LocalizerOptions& options = {});
  ~Localizer();
  Localizer(const Localizer&) = delete;
  Localizer& operator=(const Localizer&) = delete;

  // The model's camera. Images of another size with the same aspect are resized to it;
  // another aspect gives status "failed".
  const Intrinsics& intrinsics() const;
  // The references' poses, in the model's order.
  std::vector<Pose> reference_poses() const;
  // In-process path; never throws for bad image content (empty, blank, unrelated, wrong
  // aspect: a status and a message instead). Safe to call from several threads.
  Localization localize(const Image& rgb) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Batch COLMAP path (image_registrator); same result type, one per image, in order. Unreadable
// images get "failed"; images COLMAP does not register get the top-1 reference ("fallback").
// Throws Error for a missing model, a missing COLMAP binary or a failing COLMAP command.
std::vector<Localization> localize_with_colmap(const std::filesystem::path& sparse_dir,
                                               const std::vector<std::filesystem::path>& images,
                                               const LocalizerOptions& options = {});

}  // namespace splatpose::sfm
