#pragma once
// The one writer of a detection's entry in results.json (detect) and of serve's result
// lines: name, pred_score, raw_score, pred_label, the files written (relative to the
// output folder), pose, timing_ms; or name, error, pose.
#include <filesystem>
#include <nlohmann/json.hpp>
#include <optional>

#include "cli/pipeline/detector.hpp"

namespace splatpose::pipeline {

nlohmann::ordered_json detection_json(const Detection& d, const std::optional<ScoreScale>& scale,
                                      const DetectionFiles& files, const std::filesystem::path& out_dir);

}  // namespace splatpose::pipeline
