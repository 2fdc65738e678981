#include "cli/pipeline/model_dir.hpp"

#include <nlohmann/json.hpp>

#include "engine/core/error.hpp"
#include "engine/core/json_number.hpp"
#include "engine/core/atomic_file.hpp"
#include "engine/core/json_text.hpp"
#include "cli/pipeline/verdict.hpp"

namespace splatpose::pipeline {

namespace fs = std::filesystem;

fs::path point_cloud_path(const fs::path& model_dir) { return model_dir / "point_cloud.ply"; }
fs::path sparse_dir(const fs::path& model_dir) { return model_dir / "sparse"; }
fs::path model_json_path(const fs::path& model_dir) { return model_dir / "model.json"; }
fs::path view_bank_path(const fs::path& model_dir) { return model_dir / "view_bank.bin"; }

void write_model_info(const fs::path& model_dir, const ModelInfo& info) {
  nlohmann::ordered_json j;
  j["format"] = "splatpose-model-1";
  j["version"] = info.tool_version;
  j["object"] = info.object;
  j["data"] = info.data.string();
  j["camera"] = {{"width", info.camera.width}, {"height", info.camera.height}, {"fx", info.camera.fx},
                 {"fy", info.camera.fy},       {"cx", info.camera.cx},         {"cy", info.camera.cy}};
  if (info.distortion.any())
    j["camera"]["distortion"] = {{"k1", info.distortion.k1}, {"k2", info.distortion.k2}, {"k3", info.distortion.k3},
                                 {"p1", info.distortion.p1}, {"p2", info.distortion.p2}};
  j["iterations"] = info.iterations;
  j["ref_fraction"] = info.ref_fraction;
  j["seed"] = info.seed;
  j["sfm_references"] = info.sfm_references;
  j["holdout_references"] = info.holdout_references;
  j["threshold"] = info.threshold ? nlohmann::ordered_json(*info.threshold) : nlohmann::ordered_json(nullptr);
  j["threshold_rule"] = info.threshold_rule;
  j["score_span"] = info.score_span;
  j["scorer"] = {{"backbone", info.backbone},
                 {"weights_sha256", info.weights_sha256},
                 {"colour_weight", info.map.colour_weight},
                 {"colour_sigma", info.map.colour_sigma},
                 {"colour_metric", info.map.colour_metric},
                 {"subtract_p90", info.map.subtract_p90}};
  j["holdout_scores"] = info.holdout_scores;
  if (!info.holdout_pose_losses.empty() || info.pose_loss_limit)
    j["pose_refinement"] = {{"holdout_losses", info.holdout_pose_losses},
                            {"loss_limit", info.pose_loss_limit ? nlohmann::ordered_json(*info.pose_loss_limit)
                                                                : nlohmann::ordered_json(nullptr)}};
  if (!info.json_extra.empty()) j["reports"] = nlohmann::ordered_json::parse(info.json_extra);
  write_text_atomically(model_json_path(model_dir), json_text(j));
}

ModelInfo read_model_info(const fs::path& model_dir) {
  const fs::path path = model_json_path(model_dir);
  std::error_code ec;
  if (!fs::is_directory(model_dir, ec)) fail_file(model_dir, "is not a model directory (run splatpose train)");
  if (!fs::exists(path, ec))
    fail_file(path, "missing: the model is incomplete (train did not finish; rerun it, or add --resume)");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(read_text_file(path));
  } catch (const nlohmann::json::exception& e) {
    fail_file(path, std::string("is not valid JSON (") + e.what() + ")");
  }
  ModelInfo info;
  try {
    if (j.value("format", "") != "splatpose-model-1") fail_file(path, "is not a splatpose model.json (format)");
    info.object = j.at("object").get<std::string>();
    info.data = j.at("data").get<std::string>();
    const auto& c = j.at("camera");
    info.camera.width = json_integer<int>(c.at("width"), path, "camera width");
    info.camera.height = json_integer<int>(c.at("height"), path, "camera height");
    info.camera.fx = c.at("fx").get<double>();
    info.camera.fy = c.at("fy").get<double>();
    info.camera.cx = c.at("cx").get<double>();
    info.camera.cy = c.at("cy").get<double>();
    if (c.contains("distortion")) {
      const auto& d = c.at("distortion");
      info.distortion = {d.at("k1").get<double>(), d.at("k2").get<double>(), d.at("k3").get<double>(),
                         d.at("p1").get<double>(), d.at("p2").get<double>()};
      if (const std::string problem = distortion_problem(info.distortion, info.camera); !problem.empty())
        fail_file(path, problem);
    }
    info.iterations = json_integer<int>(j.at("iterations"), path, "iterations");
    info.ref_fraction = j.at("ref_fraction").get<double>();
    info.seed = json_integer<std::uint64_t>(j.at("seed"), path, "seed");
    info.sfm_references = j.at("sfm_references").get<std::vector<std::string>>();
    info.holdout_references = j.at("holdout_references").get<std::vector<std::string>>();
    if (!j.at("threshold").is_null()) info.threshold = j.at("threshold").get<double>();
    info.threshold_rule = j.at("threshold_rule").get<std::string>();
    info.tool_version = j.value("version", "");
    if (info.threshold) info.score_span = j.value("score_span", default_score_span(*info.threshold));
    info.holdout_scores = j.at("holdout_scores").get<std::vector<double>>();
    if (j.contains("pose_refinement")) {
      const auto& p = j["pose_refinement"];
      info.holdout_pose_losses = p.at("holdout_losses").get<std::vector<double>>();
      if (!p.at("loss_limit").is_null()) info.pose_loss_limit = p.at("loss_limit").get<double>();
    }
    if (j.contains("scorer")) {
      info.map.colour_weight = j["scorer"].at("colour_weight").get<float>();
      info.map.colour_sigma = j["scorer"].at("colour_sigma").get<float>();
      // Absent in a model from before the colour metric: Delta E 1976, as it was calibrated.
      if (j["scorer"].contains("colour_metric"))
        info.map.colour_metric = j["scorer"]["colour_metric"].get<scoring::ColourMetric>();
      info.map.subtract_p90 = j["scorer"].at("subtract_p90").get<bool>();
      info.backbone = j["scorer"].value("backbone", "mobilenet_v2");
      info.weights_sha256 = j["scorer"].value("weights_sha256", "");
    } else {  // the map before the colour term and the p90
      info.map.colour_weight = 0.0f;
      info.map.subtract_p90 = false;
    }
    if (j.contains("reports")) info.json_extra = j["reports"].dump();
  } catch (const nlohmann::json::exception& e) {
    fail_file(path, std::string("missing or ill-typed field (") + e.what() + ")");
  }
  if (info.camera.width <= 0 || info.camera.height <= 0 || !(info.camera.fx > 0) || !(info.camera.fy > 0))
    fail_file(path, "camera has a non-positive size or focal length");
  if (info.threshold && !(info.score_span > 0)) fail_file(path, "score_span must be positive");
  if (info.backbone != "mobilenet_v2" && info.backbone != "efficientnet_b4")
    fail_file(path, "scorer: unknown backbone '" + info.backbone + "'");
  try {
    scoring::validate(info.map);
  } catch (const Error& e) {
    fail_file(path, std::string("scorer: ") + e.what());
  }
  return info;
}

}  // namespace splatpose::pipeline
