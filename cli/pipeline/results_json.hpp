#pragma once
// The writers of the per-image files users read: a detection's entry in results.json
// (detect) and serve's result lines: name, pred_score, raw_score, pred_label, the files
// written (relative to the output folder), pose, timing_ms; or name, error, pose. And
// poses.json (localize). eval's metrics.json is written by evaluate.cpp beside them.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "cli/pipeline/detector.hpp"
#include "sfm/localizer.hpp"

namespace splatpose::pipeline {

// One image's entry of poses.json without its name: status, inliers, cam_from_world
// (OpenCV), transform_matrix (Blender c2w), ms, message; poses are null when failed.
nlohmann::json localization_json(const sfm::Localization& result);

// poses.json (names as given, in order; atomic write). A failed image has null
// cam_from_world and transform_matrix; fallback and failed carry "message".
void write_poses_json(const std::filesystem::path& path, const std::vector<std::string>& names,
                      const std::vector<sfm::Localization>& results);

nlohmann::ordered_json detection_json(const Detection& d, const std::optional<ScoreScale>& scale,
                                      const DetectionFiles& files, const std::filesystem::path& out_dir);

}  // namespace splatpose::pipeline
