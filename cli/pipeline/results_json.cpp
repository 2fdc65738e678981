#include "cli/pipeline/results_json.hpp"

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/core/json_text.hpp"
#include "engine/dataset/transforms.hpp"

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
  j["pose"] = localization_json(d.pose);
  j["timing_ms"] = {{"localize", d.localize_ms}, {"render", d.render_ms}, {"score", d.score_ms}, {"total", d.total_ms}};
  return j;
}

nlohmann::json localization_json(const sfm::Localization& l) {
  nlohmann::json e;
  e["status"] = l.status;
  e["inliers"] = l.inliers;
  if (l.status == "failed") {
    e["cam_from_world"] = nullptr;
    e["transform_matrix"] = nullptr;
  } else {
    const Eigen::Quaterniond q = l.cam_from_world.quaternion().normalized();
    e["cam_from_world"] = {{"q", {q.w(), q.x(), q.y(), q.z()}},
                           {"t", {l.cam_from_world.t.x(), l.cam_from_world.t.y(), l.cam_from_world.t.z()}}};
    const Eigen::Matrix4d c2w = blender_c2w_from_pose(l.cam_from_world);
    nlohmann::json m = nlohmann::json::array();
    for (int r = 0; r < 4; ++r) m.push_back({c2w(r, 0), c2w(r, 1), c2w(r, 2), c2w(r, 3)});
    e["transform_matrix"] = m;
  }
  e["ms"] = l.ms;
  if (!l.message.empty()) e["message"] = l.message;
  return e;
}

void write_poses_json(const std::filesystem::path& path, const std::vector<std::string>& names,
                      const std::vector<sfm::Localization>& results) {
  if (names.size() != results.size()) throw Error(path.string() + ": " + std::to_string(names.size()) + " names for " +
                                                  std::to_string(results.size()) + " results");
  nlohmann::json list = nlohmann::json::array();
  for (size_t i = 0; i < names.size(); ++i) {
    nlohmann::json e = {{"name", names[i]}};
    e.update(localization_json(results[i]));
    list.push_back(e);
  }
  write_text_atomically(path, json_text(nlohmann::json{{"images", list}}, 1));
}

}  // namespace splatpose::pipeline
