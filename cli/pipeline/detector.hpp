#pragma once
// detect: per query image, localise against the SfM model, render the pseudo-reference
// with the 3DGS model at that pose, and score query vs render through the CNN.
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "engine/dataset/image.hpp"
#include "engine/vk/commands.hpp"
#include "engine/vk/context.hpp"
#include "cli/pipeline/model_dir.hpp"
#include "cli/pipeline/pose_refinement.hpp"
#include "cli/pipeline/verdict.hpp"
#include "scoring/anomaly_map.hpp"
#include "sfm/localizer.hpp"

namespace splatpose::pipeline {

struct DetectorOptions {
  sfm::LocalizerOptions localizer;     // method "inprocess" (default) or "colmap"
  // Photometric refinement of the localised pose before the render (pose_refinement.hpp);
  // not for given poses or --against.
  RefineMode refine = RefineMode::automatic;
  // Write the view bank refinement starts from into the model folder where this detector
  // renders one (train, calibrating the threshold); otherwise it is only read from there.
  bool store_view_bank = false;
  std::filesystem::path weights;       // CNN weights (empty: the default file)
  std::optional<double> threshold;     // overrides model.json's
  // Score at these poses instead of localising (status "given"), by query name; a name
  // missing here fails. For ablations that take localisation error out (load_given_poses).
  std::map<std::string, Pose> given_poses;
  // Score each query against DIR/<query name> instead of a render (status "given", no
  // localisation; a leading test/ is dropped from the name, so eval's test/Burrs/3.png is
  // scored against DIR/Burrs/3.png): the oracle that isolates the defect's own signal, e.g. against the
  // clean twins `synth --clean-twins` writes. Empty: render as usual.
  std::filesystem::path against;
  // In a batch, localise the next query (host) while the current one is rendered and
  // scored (device); the results are the same either way. Default: on a GPU, not on a CPU
  // device, where both compete for the same cores (measured slower on lavapipe).
  std::optional<bool> overlap_localisation;
  // Called by detect() after each image with (images done, images in the batch).
  std::function<void(std::size_t, std::size_t)> on_progress;
};

// The frames of a transforms.json (e.g. OBJ/ground_truth/query_poses.json) by file_path,
// as cam_from_world. Throws Error naming the file on a bad file or an empty frame list.
std::map<std::string, Pose> load_given_poses(const std::filesystem::path& transforms_json);

struct Detection {
  std::string name;
  std::filesystem::path image_path;
  Image query;                         // RGB at the model's size (empty if unreadable)
  sfm::Localization pose;
  Image render;                        // empty when localisation failed
  scoring::AnomalyMap map;             // 224 x 224, raw values; empty when not scored
  bool scored = false;
  std::string error;                   // why it was not scored
  double localize_ms = 0, render_ms = 0, score_ms = 0, total_ms = 0;
  std::vector<gpu::StageTime> render_gpu, score_gpu;  // device time per pass of the render and the scorer
};

class Detector {
 public:
  Detector(const gpu::Context& ctx, const std::filesystem::path& model_dir, const DetectorOptions& options = {});
  // For train's threshold calibration, before model.json exists.
  Detector(const gpu::Context& ctx, const std::filesystem::path& model_dir, const ModelInfo& info,
           const DetectorOptions& options = {});
  ~Detector();
  const ModelInfo& model() const { return info_; }
  std::optional<double> threshold() const {
    return scale_ ? std::optional<double>(scale_->threshold) : std::nullopt;
  }
  // How raw scores become pred_score: the threshold in use at 0.5, with model.json's span,
  // or 2 x a --threshold given instead. Absent without a threshold.
  std::optional<ScoreScale> scale() const { return scale_; }
  // The weights file the scorer loaded and its SHA-256 (train records it in model.json).
  const std::filesystem::path& weights_path() const { return weights_path_; }
  const std::string& weights_sha256() const { return weights_sha256_; }

  // Images are decoded here; a bad file gives a Detection with `error` set, never a throw.
  // The COLMAP localiser registers the whole batch at once (its time is shared out evenly).
  std::vector<Detection> detect(const std::vector<std::filesystem::path>& images,
                                const std::vector<std::string>& names);
  Detection detect_one(const std::filesystem::path& image, const std::string& name);
  // Photometric refinement's loss for `query` (RGB at the model's size, as
  // Detection::query holds it) at `pose` (PoseRefiner::fit_loss); nullopt with
  // RefineMode::never. Train records it for the held-out views (holdout_pose_losses).
  std::optional<double> fit_loss(const Image& query, const Pose& pose);

 private:
  struct Stages;
  void render_and_score(Detection& d);
  ModelInfo info_;
  DetectorOptions options_;
  std::optional<ScoreScale> scale_;
  std::filesystem::path model_dir_, weights_path_;
  std::string weights_sha256_;
  bool overlap_ = false;
  std::unique_ptr<Stages> stages_;
};

// What a detection writes, each file atomically under out_dir/<kind>/<name>.<ext>:
//   maps/      the 224 x 224 anomaly map as float EXR, in pred_score units (unclamped: 0.5 =
//              the threshold) when there is a scale, raw values otherwise;
//   heatmaps/  that map colour-mapped at the query's size (0.5 at mid-scale; without a
//              scale the image's own maximum is the top);
//   overlays/  the heat map over the query;
//   masks/     pred_mask: map >= threshold at the query's size (only with a scale);
//   renders/   the pseudo-reference;
//   panels/    query | render | overlay with pred_mask's outline in red and `truth`'s (a
//              ground-truth mask, any size, > 0 = defect; eval passes it) in white, a colour
//              bar with the threshold marked, and a title line with the name, score and
//              verdict: panel_size() pixels.
struct DetectionFiles { std::filesystem::path anomaly_map, heatmap, overlay, mask, render, panel; };
DetectionFiles write_detection_images(const std::filesystem::path& out_dir, const Detection& d,
                                      const std::optional<ScoreScale>& scale, const Image* truth = nullptr);
// The panel of a query of width x height (the model's image size): {3 width + 40, height + 24}.
inline std::pair<int, int> panel_size(int width, int height) { return {3 * width + 40, height + 24}; }
// The anomaly map exactly as maps/<name>.exr holds it (see above).
std::vector<float> map_in_output_units(const scoring::AnomalyMap& map, const std::optional<ScoreScale>& scale);

}  // namespace splatpose::pipeline
