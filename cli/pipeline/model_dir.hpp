#pragma once
// A trained model directory (cli.md): MODEL/point_cloud.ply (standard 3DGS layout),
// MODEL/sparse/ (the SfM model and everything localisation needs, see sfm/), and
// MODEL/model.json with the settings it was trained with and the detection threshold;
// MODEL/view_bank.bin where train rendered one (a cache).
// model.json is written last: its presence marks a complete model.
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/distortion.hpp"
#include "scoring/anomaly_map.hpp"

namespace splatpose::pipeline {

struct ModelInfo {
  std::string object;                  // object folder name
  std::filesystem::path data;          // where it was trained from (absolute)
  Intrinsics camera;                   // the image size the model works at
  Distortion distortion;               // the references' lens, undone on every query image
  int iterations = 0;                  // 3DGS iterations run
  double ref_fraction = 1.0;
  std::uint64_t seed = 0;
  std::vector<std::string> sfm_references;    // reference views in the SfM model and 3DGS training
  std::vector<std::string> holdout_references;  // good views kept out of both, for the threshold
  // Detection threshold on the raw (un-normalised) anomaly map: image score and pixels above
  // it are anomalous. Absent when there were no held-out views.
  std::optional<double> threshold;
  // The anomaly map the threshold was calibrated with; detect scores with the same. A
  // model.json without it predates the colour term and the p90 and reads as
  // colour_weight 0, subtract_p90 false; one without colour_metric reads as Delta E 1976.
  scoring::MapOptions map;
  std::string threshold_rule;          // how it was chosen, in words
  // pred_score = clamp(0.5 + (raw - threshold) / score_span, 0, 1) (verdict.hpp); 0 when
  // there is no threshold.
  double score_span = 0;
  // What the threshold was calibrated with; detect and eval refuse other weights. Empty in
  // a model.json from before these were recorded (scored as it is, with a warning).
  std::string tool_version;            // the splatpose that trained it
  std::string backbone = "mobilenet_v2";
  std::string weights_sha256;
  std::vector<double> holdout_scores;
  // Photometric refinement's loss at each held-out view's known pose (how well a right pose
  // fits an unseen view) and the limit above which a refinement tries more starts
  // (pose_refinement.hpp); empty / absent in a model from before they were recorded.
  std::vector<double> holdout_pose_losses;
  std::optional<double> pose_loss_limit;
  std::string json_extra;              // training/SfM reports, free-form JSON object text
};

std::filesystem::path point_cloud_path(const std::filesystem::path& model_dir);
std::filesystem::path sparse_dir(const std::filesystem::path& model_dir);
std::filesystem::path model_json_path(const std::filesystem::path& model_dir);
// The virtual views photometric refinement starts from (pose/view_bank.hpp), rendered
// once: written by train where calibrating the threshold needed them, read by detect,
// eval, serve and localize, and rendered again where it is missing or stale.
std::filesystem::path view_bank_path(const std::filesystem::path& model_dir);

void write_model_info(const std::filesystem::path& model_dir, const ModelInfo& info);
// Throws Error("<MODEL>/model.json: ...") when the model is incomplete or the file is corrupt.
ModelInfo read_model_info(const std::filesystem::path& model_dir);

}  // namespace splatpose::pipeline
