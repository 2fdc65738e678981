#include "cli/pipeline/results_json.hpp"

namespace splatpose::pipeline {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

json detection_json(const Detection& d, const std::optional<ScoreScale>& scale, const DetectionFiles& files,
                    const fs::path& out_dir) {
  json j = {{"name", d.name}};
  if (d.scored) {
    j["pred_score"] = scale ? json(scale->pred_score(d.map.score)) : json(nullptr);
    j["raw_score"] = d.map.score;
    j["pred_label"] = scale ? json(scale->anomalous(d.map.score)) : json(nullptr);
  } else {
    j["error"] = d.error;
  }
  const auto put = [&](const char* key, const fs::path& p) {
    if (!p.empty()) j[key] = fs::relative(p, out_dir).generic_string();
  };
  put("anomaly_map", files.anomaly_map);
  put("pred_mask", files.mask);
  put("heatmap", files.heatmap);
  put("overlay", files.overlay);
  put("panel", files.panel);
  put("render", files.render);
  j["pose"] = sfm::localization_json(d.pose);
  j["timing_ms"] = {{"localize", d.localize_ms}, {"render", d.render_ms}, {"score", d.score_ms}, {"total", d.total_ms}};
  return j;
}

}  // namespace splatpose::pipeline
