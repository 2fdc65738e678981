// train -> detect -> eval through the CLI on a tiny synthetic object, the model directory
// format, and the bad inputs of the user-facing verbs.
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>

#include <algorithm>
#include <latch>
#include <thread>
#include <atomic>
#include <fstream>
#include <map>
#include <Eigen/Geometry>
#include <nlohmann/json.hpp>
#include <sstream>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/core/folder_lock.hpp"
#include "engine/core/sha256.hpp"
#include "engine/dataset/image.hpp"
#include "engine/dataset/madsim.hpp"
#include "engine/dataset/transforms.hpp"
#include "cli/pipeline/detector.hpp"
#include "cli/pipeline/model_dir.hpp"
#include "cli/pipeline/results_json.hpp"
#include "cli/pipeline/train_model.hpp"
#include "cli/pipeline/verdict.hpp"
#include "engine/pose/object_twist.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/ply.hpp"
#include "scoring/scorer.hpp"
#include "testkit/testkit.hpp"
// Last: <resolv.h>, which it includes, defines a macro `_res` that Eigen's headers use as a name.
#include <httplib.h>

using namespace splatpose;
using testkit::run_cli;
namespace fs = std::filesystem;

namespace {

int count_lines(const std::string& s) { return int(std::count(s.begin(), s.end(), '\n')); }

nlohmann::json read_json(const fs::path& p) {
  std::ifstream in(p);
  return nlohmann::json::parse(in);
}

// One JSON value per line (serve's output).
// Two scorings of one image (results.json or serve entries) agree exactly, except where
// its pose was refined photometrically: the device sums the refinement's gradients with
// atomics in no fixed order, so a refined pose, and the score at it, repeats only
// approximately. How far depends on the model this suite trains (its training sums with
// atomics too): one image's raw score spread 0.09 % over five detect runs on one, and
// differed by 3.9-4.2 % between serve and detect on another, at poses within 0.5 deg of
// each other. kRefinedTolerance is five times the larger; the unrefined images, compared
// exactly, are what checks the scorer.
constexpr double kRefinedTolerance = 0.2;
void expect_same_score(const nlohmann::json& a, const nlohmann::json& b, const std::string& what) {
  const bool refined = a["pose"]["status"] == "refined" || b["pose"]["status"] == "refined";
  for (const char* key : {"pred_score", "raw_score"}) {
    if (refined)
      EXPECT_NEAR(a[key].get<double>(), b[key].get<double>(),
                  kRefinedTolerance * std::max(1.0, std::abs(b[key].get<double>())))
          << key << ", " << what;
    else
      EXPECT_EQ(a[key], b[key]) << key << ", " << what << ": " << a.dump() << " vs " << b.dump();
  }
  EXPECT_EQ(a["pred_label"], b["pred_label"]) << what;
}

std::vector<nlohmann::json> read_json_lines(const fs::path& p) {
  std::vector<nlohmann::json> out;
  std::ifstream in(p);
  for (std::string line; std::getline(in, line);) out.push_back(nlohmann::json::parse(line));
  return out;
}

// RFC 4648 base64 with padding, for requests that carry their image inline.
std::string base64(const std::string& bytes) {
  static const char* digits = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  for (std::size_t i = 0; i < bytes.size(); i += 3) {
    const std::size_t n = std::min<std::size_t>(3, bytes.size() - i);
    std::uint32_t v = 0;
    for (std::size_t k = 0; k < 3; ++k) v = (v << 8) | (k < n ? std::uint8_t(bytes[i + k]) : 0u);
    for (std::size_t k = 0; k < 4; ++k) out += k <= n ? digits[(v >> (18 - 6 * k)) & 63] : '=';
  }
  return out;
}

// Mann-Whitney count with ties 1/2: the AUROC definition, independent of metrics/.
double brute_auroc(const std::vector<double>& s, const std::vector<int>& l) {
  double wins = 0, pairs = 0;
  for (std::size_t i = 0; i < s.size(); ++i)
    for (std::size_t j = 0; j < s.size(); ++j)
      if (l[i] == 1 && l[j] == 0) {
        pairs += 1;
        wins += s[i] > s[j] ? 1.0 : (s[i] == s[j] ? 0.5 : 0.0);
      }
  return wins / pairs;
}

// A trained model on the device, as the refinement tests use it.
struct ModelOnDevice {
  ModelOnDevice(gpu::Context& ctx, const fs::path& model_dir)
      : info(pipeline::read_model_info(model_dir)),
        gaussians(splat::read_ply(pipeline::point_cloud_path(model_dir))),
        device(ctx),
        renderer(ctx) {
    device.upload(gaussians);
  }
  pipeline::ModelInfo info;
  splat::GaussianModel gaussians;
  render::DeviceModel device;
  render::Renderer renderer;
};

// A query at the model's size, with its true pose.
struct PosedQuery {
  std::string name;
  Image image;
  Pose truth;
};

// `count` queries spread over the object's list.
std::vector<PosedQuery> spread_queries(const fs::path& obj, const Intrinsics& camera, std::size_t count) {
  const MadSimObject object = open_madsim(obj);
  const std::map<std::string, Pose> truth = pipeline::load_given_poses(obj / "ground_truth" / "query_poses.json");
  EXPECT_GE(object.queries.size(), count);
  std::vector<PosedQuery> out;
  for (std::size_t i = 0; i < count && i < object.queries.size(); ++i) {
    const QueryImage& q = object.queries[i * (object.queries.size() / count)];
    const Image image = resize_image(load_rgb(object, q.image_path), camera.width, camera.height);
    out.push_back({q.name, image, truth.at(q.name)});
  }
  return out;
}

// `pose` turned by `degrees` about `axis` (in its object frame) through the part's centre.
Pose turned(const Pose& pose, const splat::GaussianModel& g, const Eigen::Vector3d& axis, double degrees) {
  pose::Vector6d xi;
  xi << axis.normalized() * degrees * M_PI / 180, Eigen::Vector3d::Zero();
  return pose::apply_twist(pose, pose::object_frame(pose, pose::object_centre(g.positions)), xi);
}

// One object and one model for the whole file (training is the slow part), made once per
// build of the CLI binary and shared by ctest's per-test processes (testkit::shared_once).
class Pipeline : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(testkit::shared_once("pipeline-suite", SPLATPOSE_CLI, [](const fs::path& root) {
      const testkit::CliResult s = run_cli({"synth", "--out", (root / "obj").string(), "--preset", "tiny", "--size", "128",
                                            "--views", "60", "--queries", "4", "--seed", "3"}, 300);
      testkit::CliResult t = s;
      if (s.exit_code == 0)
        t = run_cli({"train", "--data", (root / "obj").string(), "--out", (root / "model").string(), "--iterations",
                     "300", "--densify-from", "50", "--densify-interval", "100", "--sh-interval", "100",
                     "--densify-until", "250", "--seed", "1"}, 600);
      std::ofstream(root / "train.json") << nlohmann::json{{"exit_code", t.exit_code}, {"output", t.output}}.dump();
    }));
    const auto done = read_json(*root_ / "train.json");
    train_ = new testkit::CliResult{done["exit_code"].get<int>(), done["output"].get<std::string>()};
  }
  static void TearDownTestSuite() {
    delete root_;
    delete train_;
  }
  static fs::path* root_;
  static testkit::CliResult* train_;
  fs::path obj() const { return *root_ / "obj"; }
  fs::path model() const { return *root_ / "model"; }
};
fs::path* Pipeline::root_ = nullptr;
testkit::CliResult* Pipeline::train_ = nullptr;

TEST_F(Pipeline, TrainWritesACompleteModel) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  EXPECT_TRUE(fs::exists(model() / "point_cloud.ply"));
  EXPECT_TRUE(fs::is_directory(model() / "sparse"));
  // Calibrating the threshold refined held-out views (this model's SfM places few views:
  // LocalizeRefinesWhatFeatureMatchingCannotPlace), so it rendered the virtual views and kept them.
  EXPECT_TRUE(fs::is_regular_file(pipeline::view_bank_path(model())));
  const pipeline::ModelInfo info = pipeline::read_model_info(model());
  EXPECT_EQ(info.camera.width, 128);
  EXPECT_EQ(info.iterations, 300);
  EXPECT_FALSE(info.holdout_references.empty());
  EXPECT_EQ(info.sfm_references.size() + info.holdout_references.size(), 60u);
  for (const std::string& h : info.holdout_references)
    EXPECT_EQ(std::count(info.sfm_references.begin(), info.sfm_references.end(), h), 0) << h << " is in both sets";
  ASSERT_TRUE(info.threshold.has_value());
  EXPECT_GT(*info.threshold, 0.0);
  EXPECT_EQ(info.holdout_scores.size(), info.holdout_references.size());
  // How a right pose fits an unseen view, and the limit above which refinement tries more
  // starts: twice the worst of them.
  ASSERT_EQ(info.holdout_pose_losses.size(), info.holdout_references.size());
  for (double l : info.holdout_pose_losses) EXPECT_TRUE(l > 0 && l < 1) << l;
  ASSERT_TRUE(info.pose_loss_limit.has_value());
  EXPECT_DOUBLE_EQ(*info.pose_loss_limit,
                   2 * *std::max_element(info.holdout_pose_losses.begin(), info.holdout_pose_losses.end()));
  // The threshold is calibrated with the default map, whose colour metric is the whitening
  // of this model's own colour error at good views: symmetric positive definite, not
  // Delta E 1976 (the renders are not exact).
  scoring::MapOptions default_map_with_metric;
  default_map_with_metric.colour_metric = info.map.colour_metric;
  EXPECT_EQ(info.map, default_map_with_metric);
  EXPECT_NE(info.map.colour_metric, scoring::kDeltaE76Metric);
  EXPECT_NO_THROW(scoring::validate(info.map));
  // What the threshold holds for: the scorer's backbone and weights, and the tool.
  EXPECT_DOUBLE_EQ(info.score_span, 2.0 * *info.threshold);
  EXPECT_EQ(info.backbone, "mobilenet_v2");
  EXPECT_EQ(info.weights_sha256, sha256_file_hex(scoring::default_weights_path("mobilenet_v2")));
  EXPECT_EQ(info.weights_sha256, scoring::pinned_weights_sha256("mobilenet_v2"))
      << "ci/fetch-weights.sh's conversion is not the pinned one";
  // The loss/PSNR/size curve: train reports every 100 of its 300 iterations.
  const std::string curve = read_text_file(model() / "training_curve.svg");
  std::size_t panels = 0;
  for (std::size_t at = curve.find("<g class=\"series\">"); at != std::string::npos; at = curve.find("<g class", at + 1)) ++panels;
  EXPECT_EQ(panels, 3u) << curve;
  const std::size_t points = curve.find("points=\"");
  ASSERT_NE(points, std::string::npos);
  const std::string first = curve.substr(points + 8, curve.find('"', points + 8) - points - 8);
  EXPECT_EQ(std::count(first.begin(), first.end(), ','), 3) << first;
  const auto version = run_cli({"--version"});
  ASSERT_FALSE(info.tool_version.empty());
  EXPECT_NE(version.output.find("splatpose " + info.tool_version + "\n"), std::string::npos) << version.output;
}

TEST_F(Pipeline, RetrainKeepsTheOldModelUntilTheNewOneIsComplete) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path dir = testkit::temp_dir("retrain");
  fs::copy(model(), dir / "model", fs::copy_options::recursive);
  const std::string before = read_text_file(dir / "model" / "model.json");
  // A run that fails (no COLMAP) leaves the finished model as it was.
  auto r = run_cli({"--quiet", "train", "--data", obj().string(), "--out", (dir / "model").string(), "--colmap",
                    "/nonexistent/colmap", "--iterations", "5"});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(read_text_file(dir / "model" / "model.json"), before);
  EXPECT_NO_THROW(pipeline::read_model_info(dir / "model"));
  EXPECT_EQ(fs::file_size(dir / "model" / "point_cloud.ply"), fs::file_size(model() / "point_cloud.ply"));
  EXPECT_TRUE(fs::is_directory(dir / "model" / "sparse"));
  // One that completes replaces it whole: nothing of the old model stays (a stale
  // checkpoint would be resumed later) and no staging folder is left behind.
  fs::create_directories(dir / "model" / "checkpoint");
  { std::ofstream(dir / "model" / "checkpoint" / "old-run") << "stale"; }
  r = run_cli({"--quiet", "train", "--data", obj().string(), "--out", (dir / "model").string(), "--iterations", "20",
               "--seed", "2"}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(pipeline::read_model_info(dir / "model").iterations, 20);
  EXPECT_FALSE(fs::exists(dir / "model" / ".new"));
  EXPECT_FALSE(fs::exists(dir / "model" / "checkpoint" / "old-run"));
  EXPECT_TRUE(fs::exists(dir / "model" / "point_cloud.ply"));
}

TEST_F(Pipeline, TwoTrainingsIntoOneFolderCannotMix) {
  const fs::path dir = testkit::temp_dir("locked") / "model";
  const FolderLock held(dir);  // what a running `train` holds
  auto r = run_cli({"--quiet", "train", "--data", obj().string(), "--out", dir.string(), "--iterations", "5"});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("in use by another splatpose run"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find(dir.string()), std::string::npos) << r.output;
  EXPECT_EQ(count_lines(r.output), 1) << r.output;
  EXPECT_FALSE(fs::exists(dir / "model.json"));
  EXPECT_FALSE(fs::exists(dir / "sparse"));
}

// --resume continues a run only on the data and options it was made with: other images
// (here one reference changed in a copy of the object) are refused before anything is
// touched, naming the record; the same data resumes (the checkpoint is at its end, so it
// goes straight to the threshold).
TEST_F(Pipeline, ResumeRefusesOtherData) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path dir = testkit::temp_dir("resume-data");
  fs::copy(model(), dir / "model", fs::copy_options::recursive);
  fs::remove(dir / "model" / "model.json");  // as an interrupted run leaves it
  fs::copy(obj(), dir / "obj", fs::copy_options::recursive);
  const fs::path changed = dir / "obj" / "train" / "good" / "3.png";
  Image img = read_image(changed);
  for (float& v : img.pixels) v = 1.0f - v;
  write_png(changed, img);
  const std::vector<std::string> common = {"--iterations", "300", "--densify-from", "50", "--densify-interval", "100",
                                           "--sh-interval", "100", "--densify-until", "250", "--seed", "1", "--resume"};
  std::vector<std::string> args = {"--quiet", "train", "--data", (dir / "obj").string(), "--out",
                                   (dir / "model").string()};
  args.insert(args.end(), common.begin(), common.end());
  const std::string checkpoint_before = read_text_file(dir / "model" / "checkpoint" / "checkpoint.json");
  auto r = run_cli(args);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("sfm_done.json"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("reference images"), std::string::npos) << r.output;
  EXPECT_EQ(count_lines(r.output), 1) << r.output;
  EXPECT_EQ(read_text_file(dir / "model" / "checkpoint" / "checkpoint.json"), checkpoint_before);
  // Another seed is another run too.
  std::vector<std::string> other_seed = {"--quiet", "train", "--data", obj().string(), "--out", (dir / "model").string()};
  other_seed.insert(other_seed.end(), common.begin(), common.end());
  other_seed[other_seed.size() - 2] = "2";
  r = run_cli(other_seed);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("--seed"), std::string::npos) << r.output;
  // The data it was made from resumes.
  args[3] = obj().string();
  r = run_cli(args, 600);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_EQ(pipeline::read_model_info(dir / "model").iterations, 300);
}

// Ctrl-C after the last iteration, while the held-out views calibrate the threshold,
// stops there (no model.json) and --resume then finishes without training again.
TEST_F(Pipeline, CtrlCDuringTheThresholdStopsAndResumeFinishes) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path dir = testkit::temp_dir("threshold-stop");
  fs::copy(model(), dir / "model", fs::copy_options::recursive);
  fs::remove(dir / "model" / "model.json");  // trained to the end, threshold not yet stored
  pipeline::TrainModelOptions o;
  o.data = obj();
  o.out = dir / "model";
  o.resume = true;
  o.train.iterations = 300;
  o.train.densify_from = 50;
  o.train.densify_interval = 100;
  o.train.sh_interval = 100;
  o.train.densify_until = 250;
  o.train.seed = 1;
  o.train.absolute_gradient = true;  // the train verb's defaults, which made the suite's model
  o.train.grad_threshold = 4e-4f;
  std::atomic<bool> stop{true};  // pressed before the threshold stage began
  o.train.stop = &stop;
  const pipeline::TrainModelResult interrupted = pipeline::train_model(testkit::context(), o);
  EXPECT_TRUE(interrupted.interrupted);
  EXPECT_FALSE(fs::exists(dir / "model" / "model.json"));
  stop = false;
  const pipeline::TrainModelResult finished = pipeline::train_model(testkit::context(), o);
  EXPECT_FALSE(finished.interrupted);
  EXPECT_EQ(finished.info.holdout_scores.size(), finished.info.holdout_references.size());
  EXPECT_TRUE(finished.info.threshold.has_value());
  EXPECT_NO_THROW(pipeline::read_model_info(dir / "model"));
}

TEST_F(Pipeline, EvalMetricsAgreeWithScoresCsv) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path out = *root_ / "eval";
  auto r = run_cli({"eval", "--data", obj().string(), "--model", model().string(), "--out", out.string()}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("eval: 16/16 queries"), std::string::npos) << "no progress: " << r.output;
  const auto m = read_json(out / "metrics.json");
  for (const char* key : {"image_auroc", "pixel_auroc", "aupro"}) {
    ASSERT_TRUE(m[key].is_number()) << key;
    EXPECT_GE(m[key].get<double>(), 0.0);
    EXPECT_LE(m[key].get<double>(), 1.0);
  }
  EXPECT_EQ(m["num_images"].get<int>(), 16);
  for (const char* type : {"Burrs", "Missing", "Stains"}) EXPECT_TRUE(m["per_type"].contains(type)) << type;
  const auto& loc = m["localization"];
  EXPECT_EQ(loc["pnp"].get<int>() + loc["refined"].get<int>() + loc["fallback"].get<int>() + loc["failed"].get<int>(),
            16);
  // synth wrote the queries' true poses: eval says how close localisation came.
  ASSERT_TRUE(loc.contains("accuracy")) << loc.dump();
  EXPECT_EQ(loc["accuracy"]["queries"].get<int>(), 16);
  EXPECT_GE(loc["accuracy"]["within_2deg_2pct"].get<double>(), 0.0);
  EXPECT_LE(loc["accuracy"]["within_2deg_2pct"].get<double>(), 1.0);
  EXPECT_GE(loc["accuracy"]["median_rotation_deg"].get<double>(), 0.0);

  // pred_score is the raw score rescaled so that the model's threshold is 0.5; the maps eval
  // writes are in the same units, unclamped; pred_label is raw >= threshold.
  const pipeline::ModelInfo info = pipeline::read_model_info(model());
  ASSERT_TRUE(info.threshold.has_value());
  const double threshold = *info.threshold, span = info.score_span;
  EXPECT_DOUBLE_EQ(m["threshold"].get<double>(), threshold);
  EXPECT_DOUBLE_EQ(m["score_normalization"]["span"].get<double>(), span);
  std::ifstream csv(out / "scores.csv");
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line, "name,type,pred_score,raw_score,pred_label");
  std::vector<double> raws;
  std::vector<int> labels;
  int tp = 0, fp = 0, tn = 0, fn = 0;
  while (std::getline(csv, line)) {
    std::stringstream ss(line);
    std::string name, type, pred, raw, label;
    std::getline(ss, name, ',');
    std::getline(ss, type, ',');
    std::getline(ss, pred, ',');
    std::getline(ss, raw, ',');
    std::getline(ss, label, ',');
    raws.push_back(std::stod(raw));
    labels.push_back(type == "good" ? 0 : 1);
    const double unclamped = 0.5 + (raws.back() - threshold) / span;
    EXPECT_NEAR(std::stod(pred), std::clamp(unclamped, 0.0, 1.0), 1e-7) << line;
    const bool anomalous = raws.back() >= threshold;
    EXPECT_EQ(label, anomalous ? "true" : "false") << line;
    (labels.back() ? (anomalous ? tp : fn) : (anomalous ? fp : tn))++;
    fs::path map = out / "maps" / name;
    map.replace_extension(".exr");
    const Image img = read_image(map);
    EXPECT_EQ(img.width, 224);
    EXPECT_EQ(img.height, 224);
    EXPECT_NEAR(*std::max_element(img.pixels.begin(), img.pixels.end()), unclamped, 1e-5 * std::max(1.0, std::abs(unclamped)))
        << name;
  }
  ASSERT_EQ(raws.size(), 16u);
  EXPECT_NEAR(m["image_auroc"].get<double>(), brute_auroc(raws, labels), 1e-12);
  const auto& at = m["at_threshold"];
  EXPECT_EQ(at["tp"].get<int>(), tp);
  EXPECT_EQ(at["fp"].get<int>(), fp);
  EXPECT_EQ(at["tn"].get<int>(), tn);
  EXPECT_EQ(at["fn"].get<int>(), fn);
  if (tp + fn > 0) {
    EXPECT_DOUBLE_EQ(at["recall"].get<double>(), double(tp) / (tp + fn));
  }
  if (tp + fp > 0) {
    EXPECT_DOUBLE_EQ(at["precision"].get<double>(), double(tp) / (tp + fp));
  }
  EXPECT_TRUE(fs::exists(out / "report.html"));
  EXPECT_TRUE(fs::exists(out / "heatmaps" / "test" / "Burrs" / "0.png"));
  // One panel per query; a defect's ground truth is outlined in white in the overlay tile
  // (the heat map's colours are never white), a good query has no outline.
  for (const std::string name : {"test/Burrs/0.png", "test/good/0.png"}) {
    const Image panel = read_image(out / "panels" / name);
    ASSERT_EQ(std::pair(panel.width, panel.height), pipeline::panel_size(128, 128)) << name;
    int white = 0;
    for (int y = 24; y < panel.height; ++y)
      for (int x = 256; x < 384; ++x)
        white += panel.at(x, y, 0) == 1.0f && panel.at(x, y, 1) == 1.0f && panel.at(x, y, 2) == 1.0f;
    if (name == "test/good/0.png") {
      EXPECT_EQ(white, 0) << name;
    } else {
      EXPECT_GT(white, 0) << name;
    }
  }
  EXPECT_NE(read_text_file(out / "report.html").find("panels/test/"), std::string::npos);
}

// --poses: every query scored at its given pose (here the true one) without localising;
// a query the file lacks fails with a reason, and a missing file is a one-line error.
TEST_F(Pipeline, EvalAtGivenPosesSkipsLocalisation) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  nlohmann::json poses = read_json(obj() / "ground_truth" / "query_poses.json");
  ASSERT_EQ(poses["frames"].size(), 16u);
  const std::string dropped = poses["frames"][0]["file_path"].get<std::string>();
  poses["frames"].erase(poses["frames"].begin());
  const fs::path file = *root_ / "given_poses.json";
  std::ofstream(file) << poses.dump();
  const fs::path out = *root_ / "eval_given";
  auto r = run_cli({"eval", "--data", obj().string(), "--model", model().string(), "--out", out.string(), "--poses",
                    file.string()}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("no given pose for " + dropped), std::string::npos) << r.output;
  const auto m = read_json(out / "metrics.json");
  EXPECT_EQ(m["localization"]["given"].get<int>(), 15);
  EXPECT_EQ(m["localization"]["failed"].get<int>(), 1);
  EXPECT_EQ(m["localization"]["pnp"].get<int>(), 0);
  EXPECT_EQ(m["num_images"].get<int>(), 15);

  // The statuses alone would pass if eval said "given" but rendered elsewhere: its
  // pseudo-reference must be the render verb's image at that pose, byte for byte (the
  // forward renderer is deterministic), and differ from the render at another pose.
  const auto render_alone = [&](const nlohmann::json& frame, const std::string& tag, int size) {
    nlohmann::json one = poses;
    one["frames"] = nlohmann::json::array({frame});
    const fs::path tf = *root_ / ("render_" + tag + ".json"), dir = *root_ / ("render_" + tag);
    fs::remove_all(dir);
    std::ofstream(tf) << one.dump();
    const auto rr = run_cli({"render", "--model", model().string(), "--transforms", tf.string(), "--out", dir.string(),
                             "--size", std::to_string(size)}, 120);
    EXPECT_EQ(rr.exit_code, 0) << rr.output;
    const std::string bytes = read_text_file(dir / frame["file_path"].get<std::string>());  // folders kept
    EXPECT_FALSE(bytes.empty()) << "render verb wrote no " << frame["file_path"];
    return bytes;
  };
  const nlohmann::json& frame = poses["frames"][0];
  const fs::path eval_render = out / "renders" / frame["file_path"].get<std::string>();
  const int eval_width = read_image_shape(eval_render).width;
  const std::string eval_bytes = read_text_file(eval_render);
  ASSERT_FALSE(eval_bytes.empty()) << eval_render;
  EXPECT_TRUE(eval_bytes == render_alone(frame, "same", eval_width)) << eval_render << " is not the render at its given pose";
  nlohmann::json other = poses["frames"][1];
  other["file_path"] = frame["file_path"];
  EXPECT_FALSE(eval_bytes == render_alone(other, "other", eval_width)) << "the check cannot tell two poses apart";

  const fs::path missing = *root_ / "no_such_poses.json";
  r = run_cli({"eval", "--data", obj().string(), "--model", model().string(), "--out", (*root_ / "eval_bad").string(),
               "--poses", missing.string()}, 120);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_EQ(count_lines(r.output), 1) << r.output;
  EXPECT_NE(r.output.find(missing.string()), std::string::npos) << r.output;
}

// COLMAP's registration reads the SfM database train left in MODEL/sparse: the
// localize, detect and eval verbs with --localizer colmap on a model made by train.
// Where feature matching cannot place a query (this small model's SfM has few points, so
// most queries fall back to a reference's pose), localize refines photometrically by
// default: those poses come much closer to the truth than the references' poses they
// started from; with --refine never they stay put.
TEST_F(Pipeline, LocalizeRefinesWhatFeatureMatchingCannotPlace) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path out = *root_ / "refine";
  fs::remove_all(out);
  fs::create_directories(out);
  const fs::path test = obj() / "test";
  auto r = run_cli({"localize", "--model", model().string(), "--images", test.string(), "--out",
                    (out / "auto.json").string()}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  r = run_cli({"localize", "--model", model().string(), "--images", test.string(), "--out",
               (out / "never.json").string(), "--refine", "never"}, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const std::map<std::string, Pose> truth = pipeline::load_given_poses(obj() / "ground_truth" / "query_poses.json");
  const auto refined = read_json(out / "auto.json")["images"], plain = read_json(out / "never.json")["images"];
  ASSERT_EQ(refined.size(), 16u);
  ASSERT_EQ(plain.size(), 16u);
  auto pose_of = [](const nlohmann::json& im) {
    Eigen::Matrix4d c2w;
    for (int i = 0; i < 4; ++i)
      for (int j = 0; j < 4; ++j) c2w(i, j) = im["transform_matrix"][i][j].get<double>();
    return pose_from_blender_c2w(c2w);
  };
  std::vector<double> before, after;
  for (std::size_t i = 0; i < 16; ++i) {
    const std::string name = plain[i]["name"].get<std::string>();
    ASSERT_EQ(refined[i]["name"].get<std::string>(), name);
    EXPECT_NE(plain[i]["status"].get<std::string>(), "refined") << name;
    const Pose& t = truth.at(fs::path(name).lexically_relative(obj()).generic_string());
    const std::string status = refined[i]["status"].get<std::string>();
    if (plain[i]["status"].get<std::string>() != "fallback") continue;
    EXPECT_EQ(status, "refined") << refined[i].dump();
    before.push_back(rotation_error_deg(pose_of(plain[i]), t));
    after.push_back(rotation_error_deg(pose_of(refined[i]), t));
  }
  ASSERT_GE(before.size(), 4u) << "the model's SfM places most queries: this test needs fallbacks";
  std::sort(before.begin(), before.end());
  std::sort(after.begin(), after.end());
  EXPECT_LT(after[after.size() / 2], 0.25 * before[before.size() / 2])
      << "median rotation error " << before[before.size() / 2] << " deg at the references' poses";

  r = run_cli({"localize", "--model", model().string(), "--images", test.string(), "--out",
               (out / "bad.json").string(), "--refine", "sometimes"});
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("--refine"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out / "bad.json"));
  // A bare sparse folder has no 3DGS model to refine with.
  r = run_cli({"localize", "--model", (model() / "sparse").string(), "--images", test.string(), "--out",
               (out / "bare.json").string(), "--refine", "always"});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("point_cloud.ply"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out / "bare.json"));
}

// Every start of the first round looks at the part from the wrong side; only the fifth
// retrieved pose is near. Above the loss limit (here 0: any loss) the second round screens
// the rest of the retrieved poses and finds the right side; below it (or without a limit,
// as for a model from before it was recorded) there is no second round.
TEST_F(Pipeline, RefinementAboveTheLossLimitTriesTheOtherRetrievedPoses) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  gpu::Context& ctx = testkit::context();
  ModelOnDevice m(ctx, model());
  pose::PoseRefiner refiner(ctx, m.gaussians);
  for (const PosedQuery& q : spread_queries(obj(), m.info.camera, 3)) {
    SCOPED_TRACE(q.name);
    auto turn = [&](const Eigen::Vector3d& axis, double deg) { return turned(q.truth, m.gaussians, axis, deg); };
    sfm::Localization wrong_side;
    wrong_side.status = "fallback";
    wrong_side.cam_from_world = turn({0, 1, 0}, 180);
    wrong_side.retrieved = {turn({1, 0, 0}, 170), turn({1, 1, 0}, 160), turn({0, 1, 1}, 150), turn({1, 0, 1}, 175),
                            turn({0, 1, 0.3}, 9)};
    auto refined = [&](std::optional<double> limit) {
      sfm::Localization l = wrong_side;
      pipeline::refine_localization(l, refiner, m.renderer, m.device, m.info.camera, q.image, {.loss_limit = limit});
      return l;
    };
    const sfm::Localization second = refined(0.0);
    EXPECT_EQ(second.status, "refined");
    EXPECT_NE(second.message.find("a second round of 3 more starts found a better pose"), std::string::npos)
        << second.message;
    EXPECT_LT(rotation_error_deg(second.cam_from_world, q.truth), 2.0) << second.message;
    for (std::optional<double> limit : {std::optional<double>(1.0), std::optional<double>()}) {
      const sfm::Localization one = refined(limit);
      EXPECT_EQ(one.message.find("second round"), std::string::npos) << one.message;
      EXPECT_GT(rotation_error_deg(one.cam_from_world, q.truth), 2.0) << "the first round alone found the right side";
    }
  }
}

// Every pose the localisation offers looks at the part from the wrong side. Refinement as
// detect and localize run it (pipeline::ModelRefinement) also starts from the virtual views
// it renders from the references' poses on the first query, and one of those finds the
// right side; given no references (no bank) it cannot. The bank's one-off time counts to
// the first query, and only to it.
TEST_F(Pipeline, RefinementStartsFromVirtualViewsWhereNoOfferedPoseIsNear) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  gpu::Context& ctx = testkit::context();
  ModelOnDevice m(ctx, model());
  const std::vector<Pose> references = sfm::Localizer(pipeline::sparse_dir(model())).reference_poses();
  ASSERT_FALSE(references.empty());
  pipeline::ModelRefinement with_bank(ctx, m.gaussians, references, m.info.pose_loss_limit);
  pipeline::ModelRefinement without(ctx, m.gaussians, {}, m.info.pose_loss_limit);
  bool first = true;
  for (const PosedQuery& q : spread_queries(obj(), m.info.camera, 3)) {
    SCOPED_TRACE(q.name);
    auto turn = [&](const Eigen::Vector3d& axis, double deg) { return turned(q.truth, m.gaussians, axis, deg); };
    sfm::Localization wrong_side;
    wrong_side.status = "fallback";
    wrong_side.cam_from_world = turn({0, 1, 0}, 180);
    wrong_side.retrieved = {turn({1, 0, 0}, 170), turn({1, 1, 0}, 160), turn({0, 1, 1}, 150)};
    sfm::Localization l = wrong_side;
    with_bank.refine(l, m.renderer, m.device, m.info.camera, q.image);
    ASSERT_NE(with_bank.bank(), nullptr);
    EXPECT_GT(with_bank.bank()->size(), 0u);
    EXPECT_EQ(l.status, "refined");
    EXPECT_NE(l.message.find("a virtual view's pose"), std::string::npos) << l.message;
    // The right side (how close a descent gets there depends on how well this
    // 300-iteration model fits), against the wrong side without the bank.
    EXPECT_LT(rotation_error_deg(l.cam_from_world, q.truth), 5.0) << l.message;
    // Only the first query carries the bank's time.
    if (first) {
      EXPECT_GT(with_bank.last_bank_ms(), 0.0);
      EXPECT_GE(with_bank.last_bank_ms(), with_bank.bank()->build_ms());
      EXPECT_GE(l.photometric_ms, with_bank.last_bank_ms());
    } else {
      EXPECT_EQ(with_bank.last_bank_ms(), 0.0);
    }
    EXPECT_GE(l.ms, l.photometric_ms);
    first = false;
    sfm::Localization alone = wrong_side;
    without.refine(alone, m.renderer, m.device, m.info.camera, q.image);
    EXPECT_EQ(without.bank(), nullptr);
    EXPECT_GT(rotation_error_deg(alone.cam_from_world, q.truth), 45.0) << "found without the bank: " << alone.message;
  }
}

// Detect, eval, serve and localize read the view bank train kept instead of rendering it
// again, but only for the model it was rendered from: a damaged bank, or one made for other
// Gaussians or references, is rendered again, and replaced only where the caller stores
// banks (train).
TEST_F(Pipeline, TheViewBankIsReadBackOnlyForTheModelItWasRenderedFrom) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  ASSERT_TRUE(fs::is_regular_file(pipeline::view_bank_path(model())));
  const fs::path dir = *root_ / "bank-model";
  fs::remove_all(dir);
  fs::create_directories(dir);
  fs::copy_file(pipeline::point_cloud_path(model()), pipeline::point_cloud_path(dir));
  fs::copy_file(pipeline::view_bank_path(model()), pipeline::view_bank_path(dir));
  gpu::Context& ctx = testkit::context();
  ModelOnDevice m(ctx, model());
  const std::vector<Pose> references = sfm::Localizer(pipeline::sparse_dir(model())).reference_poses();
  const Image query = spread_queries(obj(), m.info.camera, 1).at(0).image;
  struct Got {
    bool read = false;
    std::vector<Pose> nearest;
  };
  auto bank_in_dir = [&](bool store, const splat::GaussianModel& of = {}, std::vector<Pose> refs = {}) {
    pipeline::ModelRefinement r(ctx, of.size() ? of : m.gaussians, refs.empty() ? references : refs,
                                m.info.pose_loss_limit, dir, store);
    const pose::ViewBank* bank = r.view_bank(m.renderer, m.device, m.info.camera);
    EXPECT_NE(bank, nullptr);
    return bank ? Got{r.bank_was_read(), bank->nearest(query, 3)} : Got{};
  };
  const Got trained = bank_in_dir(false);
  EXPECT_TRUE(trained.read) << "the bank train wrote was not taken for this model";
  ASSERT_EQ(trained.nearest.size(), 3u);

  const std::string whole = read_text_file(pipeline::view_bank_path(dir));
  write_text_atomically(pipeline::view_bank_path(dir), whole.substr(0, whole.size() / 2));
  EXPECT_FALSE(bank_in_dir(false).read);
  EXPECT_EQ(fs::file_size(pipeline::view_bank_path(dir)), whole.size() / 2) << "replaced without store";
  const Got rendered = bank_in_dir(true);
  EXPECT_FALSE(rendered.read);
  const Got again = bank_in_dir(false);
  EXPECT_TRUE(again.read) << "the damaged bank was not replaced";
  ASSERT_EQ(again.nearest.size(), 3u);
  for (std::size_t k = 0; k < 3; ++k) {  // the same views (1e-4 deg: acos's rounding near 1)
    EXPECT_LT(rotation_error_deg(again.nearest[k], trained.nearest[k]), 1e-4) << k;
    EXPECT_LT(rotation_error_deg(rendered.nearest[k], trained.nearest[k]), 1e-4) << k;
    EXPECT_LT((again.nearest[k].t - trained.nearest[k].t).norm(), 1e-9) << k;
  }

  // Far too large to be a bank: refused without reading it (sparse on most file systems).
  const fs::path kept = dir / "kept.bin";
  fs::copy_file(pipeline::view_bank_path(dir), kept);
  fs::resize_file(pipeline::view_bank_path(dir), (std::uintmax_t(1) << 28) + 1);
  EXPECT_FALSE(bank_in_dir(false).read);
  fs::rename(kept, pipeline::view_bank_path(dir));

  splat::GaussianModel moved = m.gaussians;
  moved.positions[0] += 0.01f;
  EXPECT_FALSE(bank_in_dir(false, moved).read) << "a bank of other Gaussians was used";
  EXPECT_FALSE(bank_in_dir(false, {}, {references.begin() + 1, references.end()}).read)
      << "a bank of other references was used";
  EXPECT_TRUE(bank_in_dir(false).read) << "rendering for another model replaced the bank";
}

TEST_F(Pipeline, ColmapLocalizerWorksOnATrainedModel) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  // Every connection to the database was closed before the model moved into place: its
  // contents are in database.db itself, not in a write-ahead log beside it.
  EXPECT_TRUE(fs::exists(model() / "sparse" / "database.db"));
  EXPECT_FALSE(fs::exists(model() / "sparse" / "database.db-wal"));
  const fs::path out = *root_ / "colmap_loc";
  fs::remove_all(out);
  fs::create_directories(out);
  const std::string q0 = (obj() / "test" / "good" / "0.png").string(), q1 = (obj() / "test" / "Burrs" / "1.png").string();
  auto r = run_cli({"localize", "--model", model().string(), "--images", q0, q1, "--out", (out / "poses.json").string(),
                    "--localizer", "colmap"}, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // COLMAP may leave one of two tiny queries unregistered (status fallback); eval's
  // count below shows that it registers at all.
  const auto poses = read_json(out / "poses.json");
  ASSERT_EQ(poses["images"].size(), 2u);
  for (const auto& im : poses["images"]) EXPECT_NE(im["status"].get<std::string>(), "failed") << im.dump();
  r = run_cli({"detect", "--model", model().string(), "--images", q0, q1, "--out", (out / "detect").string(),
               "--localizer", "colmap"}, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // COLMAP's own registrations, as they are: refinement would take over the ones with few inliers.
  r = run_cli({"eval", "--data", obj().string(), "--model", model().string(), "--out", (out / "eval").string(),
               "--localizer", "colmap", "--limit-per-type", "1", "--refine", "never"}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto m = read_json(out / "eval" / "metrics.json");
  EXPECT_GT(m["localization"]["pnp"].get<int>(), 0) << m.dump();
}

// The oracle: every query scored against DIR/<type>/<n>.png instead of a render. Against
// the object's own test/ folder each query meets itself: every raw score is exactly 0 and
// the pseudo-reference eval writes is that image; a missing twin fails naming the file.
TEST_F(Pipeline, EvalAgainstAFolderScoresEachQueryAgainstItsTwin) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path out = *root_ / "eval_against";
  fs::remove_all(out);
  auto r = run_cli({"eval", "--data", obj().string(), "--model", model().string(), "--out", out.string(), "--against",
                    (obj() / "test").string()}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto m = read_json(out / "metrics.json");
  EXPECT_EQ(m["localization"]["given"].get<int>(), 16);
  EXPECT_EQ(m["num_images"].get<int>(), 16);
  std::ifstream csv(out / "scores.csv");
  std::string line;
  std::getline(csv, line);
  int rows = 0;
  while (std::getline(csv, line)) {
    ++rows;
    std::stringstream ss(line);
    std::string name, type, pred, raw;
    std::getline(ss, name, ',');
    std::getline(ss, type, ',');
    std::getline(ss, pred, ',');
    std::getline(ss, raw, ',');
    EXPECT_EQ(raw, "0") << line;
  }
  EXPECT_EQ(rows, 16);
  const Image query = read_image(obj() / "test" / "Burrs" / "1.png");
  const Image pseudo = read_image(out / "renders" / "test" / "Burrs" / "1.png");
  EXPECT_EQ(pseudo.width, query.width);
  EXPECT_TRUE(query.pixels == pseudo.pixels) << "the pseudo-reference is not the twin";

  const fs::path partial = *root_ / "against_partial";
  fs::remove_all(partial);
  fs::copy(obj() / "test", partial, fs::copy_options::recursive);
  fs::remove(partial / "Stains" / "2.png");
  r = run_cli({"eval", "--data", obj().string(), "--model", model().string(), "--out", (*root_ / "eval_bad2").string(),
               "--against", partial.string()}, 600);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find((partial / "Stains" / "2.png").string()), std::string::npos) << r.output;
}

// A test folder of good images only (a production line's day): no AUROC is defined, yet
// eval scores every image and says so instead of failing.
TEST_F(Pipeline, EvalOnGoodQueriesOnlyWritesScoresAndNullMetrics) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path good = *root_ / "good_only";
  fs::remove_all(good);
  fs::create_directories(good / "test");
  fs::copy_file(obj() / "transforms.json", good / "transforms.json");
  fs::copy(obj() / "train", good / "train", fs::copy_options::recursive);
  fs::copy(obj() / "test" / "good", good / "test" / "good", fs::copy_options::recursive);
  const fs::path out = *root_ / "eval_good_only";
  auto r = run_cli({"eval", "--data", good.string(), "--model", model().string(), "--out", out.string()}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("image AUROC is undefined"), std::string::npos) << r.output;
  const auto m = read_json(out / "metrics.json");
  for (const char* key : {"image_auroc", "pixel_auroc", "aupro"}) EXPECT_TRUE(m[key].is_null()) << key << ": " << m[key];
  EXPECT_EQ(m["num_images"].get<int>(), 4);
  EXPECT_TRUE(m["per_type"].empty());
  std::ifstream csv(out / "scores.csv");
  EXPECT_EQ(count_lines(std::string(std::istreambuf_iterator<char>(csv), {})), 1 + 4);
  EXPECT_TRUE(fs::exists(out / "report.html"));
}

TEST_F(Pipeline, SameFileNamesFromDifferentFoldersKeepTheirOwnOutputs) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path out = testkit::temp_dir("collide");
  const fs::path burr = obj() / "test" / "Burrs" / "0.png", good = obj() / "test" / "good" / "0.png";
  auto r = run_cli({"--quiet", "detect", "--model", model().string(), "--images", burr.string(), good.string(),
                    good.string(), "--out", (out / "detect").string()}, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto res = read_json(out / "detect" / "results.json");
  ASSERT_EQ(res["images"].size(), 2u) << "the file given twice is scored once";
  EXPECT_EQ(res["images"][0]["name"], "Burrs/0.png");
  EXPECT_EQ(res["images"][1]["name"], "good/0.png");
  EXPECT_TRUE(fs::exists(out / "detect" / "heatmaps" / "Burrs" / "0.png"));
  EXPECT_TRUE(fs::exists(out / "detect" / "heatmaps" / "good" / "0.png"));

  // render keeps each frame's folders: every query pose gets its own file.
  const auto poses = read_json(obj() / "ground_truth" / "query_poses.json");
  r = run_cli({"--quiet", "render", "--model", model().string(), "--transforms",
               (obj() / "ground_truth" / "query_poses.json").string(), "--size", "32", "--out", (out / "render").string()});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::size_t written = 0;
  for (const auto& e : fs::recursive_directory_iterator(out / "render")) written += e.is_regular_file();
  EXPECT_EQ(written, poses["frames"].size());
  EXPECT_GT(written, 4u) << "the object has queries of several types with the same numbers";
  // Two frames with one file_path cannot both be written: refused, nothing rendered.
  nlohmann::json twice = poses;
  twice["frames"].push_back(poses["frames"][0]);
  { std::ofstream(out / "twice.json") << twice.dump(); }
  r = run_cli({"--quiet", "render", "--model", model().string(), "--transforms", (out / "twice.json").string(), "--size",
               "32", "--out", (out / "render_twice").string()});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("twice.json"), std::string::npos) << r.output;
  EXPECT_EQ(count_lines(r.output), 1) << r.output;
  EXPECT_FALSE(fs::exists(out / "render_twice"));
}

TEST_F(Pipeline, DetectWritesResultsAndSurvivesBadImages) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path in = *root_ / "detect_in";
  fs::remove_all(in);  // the shared root outlives a run of this test
  fs::remove_all(*root_ / "detect_out");
  fs::create_directories(in);
  fs::copy_file(obj() / "test" / "Burrs" / "0.png", in / "burrs0.png");
  fs::copy_file(obj() / "test" / "good" / "0.png", in / "good0.png");
  // An unrelated image (noise), one of another aspect ratio, and a corrupt PNG.
  Image noise(128, 128, 3);
  std::mt19937 rng(5);
  for (float& v : noise.pixels) v = std::uniform_real_distribution<float>(0, 1)(rng);
  write_png(in / "noise.png", noise);
  write_png(in / "wide.png", Image(200, 100, 3, 0.5f));
  { std::ofstream(in / "corrupt.png") << "\x89PNG\r\n\x1a\n garbage"; }
  // A file name that is not UTF-8 (Latin-1 "café"): JSON cannot hold it as it is.
  fs::copy_file(obj() / "test" / "good" / "0.png", in / "caf\xe9.png");
  const fs::path out = *root_ / "detect_out";
  auto r = run_cli({"detect", "--model", model().string(), "--images", in.string(), "--out", out.string()}, 300);
  // Images that could not be scored make the run fail, after every other one is written.
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("2 of 6 images could not be scored"), std::string::npos) << r.output;
  const auto res = read_json(out / "results.json");
  ASSERT_EQ(res["images"].size(), 6u);
  EXPECT_EQ(res["complete"], true);
  std::map<std::string, nlohmann::json> by_name;
  for (const auto& j : res["images"]) by_name[j["name"].get<std::string>()] = j;
  // Its invalid byte is written as U+FFFD; its outputs are there under its real name.
  const std::string replaced = "caf\xef\xbf\xbd.png";
  ASSERT_TRUE(by_name.count(replaced)) << res.dump();
  EXPECT_TRUE(fs::exists(out / "heatmaps" / "caf\xe9.png"));
  for (const std::string name : {"burrs0.png", "good0.png", "noise.png", replaced.c_str()}) {
    const auto& j = by_name.at(name);
    EXPECT_TRUE(j["pred_score"].is_number()) << name;
    EXPECT_TRUE(j["raw_score"].is_number()) << name;
    EXPECT_TRUE(j["pred_label"].is_boolean()) << name;
    EXPECT_EQ(j["pred_label"].get<bool>(), j["pred_score"].get<double>() >= 0.5) << name;
    EXPECT_TRUE(j["timing_ms"]["total"].is_number()) << name;
    if (name == replaced) continue;  // its paths in the JSON carry the U+FFFD too
    for (const char* file : {"heatmap", "overlay", "pred_mask", "anomaly_map", "render"})
      EXPECT_TRUE(fs::exists(out / j[file].get<std::string>())) << name << " " << file;
    EXPECT_EQ(j["anomaly_map"], "maps/" + fs::path(name).stem().string() + ".exr") << name;
    const Image map = read_image(out / j["anomaly_map"].get<std::string>());
    EXPECT_EQ(map.width, 224);
    EXPECT_NEAR(std::clamp(double(*std::max_element(map.pixels.begin(), map.pixels.end())), 0.0, 1.0),
                j["pred_score"].get<double>(), 1e-6)
        << name;
    const Image mask = read_image(out / j["pred_mask"].get<std::string>());
    EXPECT_EQ(mask.width, 128) << "the mask is at the query's size";
    const ImageShape panel = read_image_shape(out / "panels" / (fs::path(name).stem().string() + ".png"));
    EXPECT_EQ(std::pair(panel.width, panel.height), pipeline::panel_size(128, 128)) << name;
  }
  for (const char* name : {"wide.png", "corrupt.png"}) {
    const auto& j = by_name.at(name);
    EXPECT_FALSE(j.contains("pred_score")) << name;
    EXPECT_EQ(j["pose"]["status"], "failed") << name;
    EXPECT_NE(j["error"].get<std::string>().find(name), std::string::npos) << j.dump();
  }
  // An unrelated image has no 2D-3D matches: it falls back to the top-1 reference pose,
  // which photometric refinement may move to one that matches the noise a little better
  // (how high it scores depends on the model's quality, which this short run does not reach).
  const std::string noise_status = by_name["noise.png"]["pose"]["status"];
  EXPECT_TRUE(noise_status == "fallback" || noise_status == "refined") << by_name["noise.png"].dump();
}

// anomalib's convention: the threshold maps to 0.5, and detect and eval give one image one
// pred_score. --threshold set to an image's own raw score puts it exactly at 0.5 and
// anomalous (>=); --fail-on-anomaly and --json serve scripts.
TEST_F(Pipeline, DetectAndEvalGiveAnImageTheSamePredScore) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path out = *root_ / "same_score";
  fs::remove_all(out);
  auto r = run_cli({"--quiet", "eval", "--data", obj().string(), "--model", model().string(), "--out",
                    (out / "eval").string(), "--limit-per-type", "1"}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::map<std::string, std::pair<double, double>> eval_scores;  // name -> (pred, raw)
  {
    std::ifstream csv(out / "eval" / "scores.csv");
    std::string line;
    std::getline(csv, line);
    while (std::getline(csv, line)) {
      std::stringstream ss(line);
      std::string name, type, pred, raw;
      std::getline(ss, name, ',');
      std::getline(ss, type, ',');
      std::getline(ss, pred, ',');
      std::getline(ss, raw, ',');
      eval_scores[name] = {std::stod(pred), std::stod(raw)};
    }
  }
  ASSERT_EQ(eval_scores.size(), 4u);
  r = run_cli({"detect", "--model", model().string(), "--images", (obj() / "test").string(), "--out",
               (out / "detect").string(), "--quiet", "--json", "--report"}, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto summary = nlohmann::json::parse(r.output);  // stdout holds the summary alone
  EXPECT_EQ(summary["images"].get<int>(), 16);
  const auto res = read_json(out / "detect" / "results.json");
  int compared = 0, anomalous = 0;
  double highest_raw = 0;
  std::string highest;
  for (const auto& j : res["images"]) {
    anomalous += j["pred_label"].get<bool>();
    if (j["raw_score"].get<double>() > highest_raw) highest_raw = j["raw_score"], highest = j["name"];
    const bool refined = j["pose"]["status"] == "refined";  // see expect_same_score
    const auto it = eval_scores.find("test/" + j["name"].get<std::string>());
    if (it == eval_scores.end()) continue;
    ++compared;
    const double tolerance = refined ? kRefinedTolerance : 1e-6;
    EXPECT_NEAR(j["raw_score"].get<double>(), it->second.second, tolerance * std::max(1.0, it->second.second)) << it->first;
    EXPECT_NEAR(j["pred_score"].get<double>(), it->second.first, refined ? kRefinedTolerance : 1e-7) << it->first;
  }
  EXPECT_EQ(compared, 4);
  EXPECT_EQ(summary["anomalous"].get<int>(), anomalous);
  // --report: every image with its panel, highest score first.
  const std::string html = read_text_file(out / "detect" / "report.html");
  std::size_t panels = 0;
  for (std::size_t at = html.find("<img src=\"panels/"); at != std::string::npos; at = html.find("<img src=\"panels/", at + 1))
    ++panels;
  EXPECT_EQ(panels, 16u);
  EXPECT_NE(html.find("16 images: " + std::to_string(anomalous) + " anomalous,"), std::string::npos);
  const std::size_t first_row = html.find("<tr><td>");
  ASSERT_NE(first_row, std::string::npos);
  EXPECT_EQ(html.substr(first_row + 8, highest.size() + 5), highest + "</td>") << "the highest-scored image first";

  // The threshold arithmetic needs a score that repeats exactly: the image at its pose
  // unrefined (see expect_same_score).
  const fs::path one = obj() / "test" / highest;
  r = run_cli({"detect", "--model", model().string(), "--images", one.string(), "--out", (out / "base").string(),
               "--refine", "never", "--quiet"}, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const double base_raw = read_json(out / "base" / "results.json")["images"][0]["raw_score"].get<double>();
  char threshold[64];
  std::snprintf(threshold, sizeof threshold, "%.17g", base_raw);
  r = run_cli({"detect", "--model", model().string(), "--images", one.string(), "--out", (out / "at").string(),
               "--threshold", threshold, "--fail-on-anomaly", "--quiet", "--refine", "never"}, 300);
  EXPECT_EQ(r.exit_code, 3) << r.output;
  const auto at = read_json(out / "at" / "results.json")["images"][0];
  EXPECT_NEAR(at["pred_score"].get<double>(), 0.5, 1e-12) << at.dump();
  EXPECT_TRUE(at["pred_label"].get<bool>()) << at.dump();
  EXPECT_DOUBLE_EQ(read_json(out / "at" / "results.json")["score_normalization"]["span"].get<double>(), 2.0 * base_raw)
      << "a --threshold gets the span train gives its own";
  r = run_cli({"detect", "--model", model().string(), "--images", one.string(), "--out", (out / "above").string(),
               "--threshold", std::to_string(base_raw * 4 + 1), "--fail-on-anomaly", "--quiet", "--refine", "never"},
              300);
  EXPECT_EQ(r.exit_code, 0) << r.output;
  EXPECT_FALSE(read_json(out / "above" / "results.json")["images"][0]["pred_label"].get<bool>());
}

// A model is scored only with the weights its threshold was calibrated with.
TEST_F(Pipeline, DetectRefusesWeightsOtherThanTheModels) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path dir = testkit::temp_dir("other_weights");
  fs::copy(model(), dir / "model", fs::copy_options::recursive);
  nlohmann::json j = read_json(dir / "model" / "model.json");
  j["scorer"]["weights_sha256"] = std::string(64, '0');
  write_text_atomically(dir / "model" / "model.json", j.dump(2));
  auto r = run_cli({"detect", "--model", (dir / "model").string(), "--images", (obj() / "test" / "good" / "0.png").string(),
                    "--out", (dir / "out").string()});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(count_lines(r.output), 1) << r.output;
  EXPECT_NE(r.output.find("was calibrated with other mobilenet_v2 weights"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir / "out" / "results.json"));
}

// serve over stdin: the same results as detect for the same images; a malformed line, a
// request without an image, a missing file and a corrupt PNG each get an error line and the
// service goes on; SIGTERM ends it with exit 0 and no response lost or cut.
TEST_F(Pipeline, ServeAnswersLikeDetectAndSurvivesBadRequests) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path dir = testkit::temp_dir("serve");
  const fs::path good = obj() / "test" / "good" / "1.png", burr = obj() / "test" / "Burrs" / "2.png";
  { std::ofstream(dir / "corrupt.png") << "\x89PNG\r\n\x1a\n garbage"; }
  {
    std::ofstream req(dir / "requests.txt");
    req << nlohmann::json{{"image", good.string()}, {"id", 1}}.dump() << "\n"
        << "{not json\n"
        << "\n"
        << nlohmann::json{{"id", "no image"}}.dump() << "\n"
        << nlohmann::json{{"image", (dir / "missing.png").string()}, {"id", 3}}.dump() << "\n"
        << nlohmann::json{{"image", (dir / "corrupt.png").string()}, {"id", 4}}.dump() << "\n"
        << nlohmann::json{{"image", burr.string()}, {"id", 5}, {"name", "Burrs/2.png"}}.dump() << "\n"
        << nlohmann::json{{"image_base64", base64(read_text_file(good))}, {"id", 6}}.dump() << "\n"
        << nlohmann::json{{"image_base64", "not*base64"}, {"id", 7}}.dump() << "\n";
  }
  const std::string cli = SPLATPOSE_CLI;
  const std::string cmd = "timeout 300 '" + cli + "' --quiet serve --model '" + model().string() + "' < '" +
                          (dir / "requests.txt").string() + "' > '" + (dir / "out.txt").string() + "' 2> '" +
                          (dir / "err.txt").string() + "'";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << read_text_file(dir / "err.txt");
  std::vector<nlohmann::json> lines = read_json_lines(dir / "out.txt");
  ASSERT_EQ(lines.size(), 8u) << "one line per request, the blank line skipped";
  EXPECT_EQ(lines[0]["id"], 1);
  EXPECT_TRUE(lines[0]["pred_score"].is_number()) << lines[0].dump();
  EXPECT_TRUE(lines[1]["id"].is_null());
  EXPECT_NE(lines[1]["error"].get<std::string>().find("request 2: not JSON"), std::string::npos) << lines[1].dump();
  EXPECT_EQ(lines[2]["id"], "no image");
  EXPECT_NE(lines[2]["error"].get<std::string>().find("needs \"image\""), std::string::npos) << lines[2].dump();
  EXPECT_NE(lines[3]["error"].get<std::string>().find("missing.png"), std::string::npos) << lines[3].dump();
  EXPECT_NE(lines[4]["error"].get<std::string>().find("corrupt.png"), std::string::npos) << lines[4].dump();
  EXPECT_EQ(lines[5]["name"], "Burrs/2.png");
  expect_same_score(lines[6], lines[0], "the image inline, as base64, scores as its file");
  EXPECT_NE(lines[7]["error"].get<std::string>().find("is not base64"), std::string::npos) << lines[7].dump();

  auto r = run_cli({"--quiet", "detect", "--model", model().string(), "--images", good.string(), burr.string(), "--out",
                    (dir / "detect").string()}, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto res = read_json(dir / "detect" / "results.json");
  for (const auto& [served, detected] : {std::pair(lines[0], res["images"][0]), std::pair(lines[5], res["images"][1])})
    expect_same_score(served, detected, "served and detected");

  // Two models: a request names one by its folder; without a name it is refused.
  fs::copy(model(), dir / "second", fs::copy_options::recursive);
  {
    std::ofstream req(dir / "two.txt");
    req << nlohmann::json{{"image", good.string()}, {"id", 1}, {"model", "second"}}.dump() << "\n"
        << nlohmann::json{{"image", good.string()}, {"id", 2}}.dump() << "\n"
        << nlohmann::json{{"image", good.string()}, {"id", 3}, {"model", "third"}}.dump() << "\n";
  }
  const std::string two = "timeout 300 '" + cli + "' --quiet serve --model '" + model().string() + "' --model '" +
                          (dir / "second").string() + "' < '" + (dir / "two.txt").string() + "' > '" +
                          (dir / "two.out").string() + "' 2>&1";
  ASSERT_EQ(std::system(two.c_str()), 0) << read_text_file(dir / "two.out");
  std::vector<nlohmann::json> answers = read_json_lines(dir / "two.out");
  ASSERT_EQ(answers.size(), 3u);
  expect_same_score(answers[0], lines[0], "the copy scores as the model");
  EXPECT_NE(answers[1]["error"].get<std::string>().find("holds 2 models"), std::string::npos) << answers[1].dump();
  EXPECT_NE(answers[2]["error"].get<std::string>().find("no model named 'third' (models: model, second)"),
            std::string::npos)
      << answers[2].dump();

  // SIGTERM while waiting for the next request: the answered ones are all there, exit 0.
  // (stdin stays open: the service is waiting, not at end of input.)
  write_text_atomically(dir / "term.sh",
                        "cd \"$1\" && mkfifo in.fifo || exit 9\n"
                        "\"$2\" --quiet serve --model \"$3\" < in.fifo > term.txt 2> term.err &\n"
                        "pid=$!\n"
                        "exec 3> in.fifo\n"
                        "head -1 requests.txt >&3\n"
                        "for i in $(seq 3000); do [ -s term.txt ] && break; sleep 0.1; done\n"
                        "kill -TERM $pid\n"
                        "wait $pid\n");
  const std::string term = "timeout 300 sh '" + (dir / "term.sh").string() + "' '" + dir.string() + "' '" + cli + "' '" +
                           model().string() + "'";
  EXPECT_EQ(std::system(term.c_str()), 0) << read_text_file(dir / "term.err");
  const std::string answered = read_text_file(dir / "term.txt");
  EXPECT_EQ(count_lines(answered), 1) << answered;
  EXPECT_EQ(nlohmann::json::parse(answered)["id"], 1) << answered;
}

// `splatpose serve --listen 127.0.0.1:0` as our own child (so its exit status can be read),
// stdout and stderr in DIR/out.txt and DIR/err.txt; killed if a test ends without stop().
class ServeProcess {
 public:
  ServeProcess(const fs::path& model, const fs::path& dir, std::vector<std::string> extra) : dir_(dir) {
    const std::string cli = SPLATPOSE_CLI, out = (dir / "out.txt").string(), err = (dir / "err.txt").string();
    posix_spawn_file_actions_t files;
    posix_spawn_file_actions_init(&files);
    posix_spawn_file_actions_addopen(&files, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&files, 2, err.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    std::vector<std::string> args{cli, "serve", "--model", model.string(), "--listen", "127.0.0.1:0"};
    args.insert(args.end(), extra.begin(), extra.end());
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    if (posix_spawn(&pid_, cli.c_str(), &files, nullptr, argv.data(), environ) != 0) pid_ = 0;
    posix_spawn_file_actions_destroy(&files);
  }
  ~ServeProcess() {
    if (pid_ > 0) ::kill(pid_, SIGKILL), ::waitpid(pid_, nullptr, 0);
  }
  // The port it listens on, once it says so (up to 5 min: a loaded machine starts slowly); 0 if never.
  int port() const {
    for (int i = 0; i < 3000 && pid_ > 0; ++i) {
      const std::string out = fs::exists(dir_ / "out.txt") ? read_text_file(dir_ / "out.txt") : "";
      const std::size_t at = out.find("listening on http://127.0.0.1:");
      if (at != std::string::npos && out.find('\n', at) != std::string::npos) return std::stoi(out.substr(at + 30));
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return 0;
  }
  // SIGTERM, then its wait status; -1 if it is still running 30 s later.
  int stop() {
    ::kill(pid_, SIGTERM);
    int status = 0;
    for (int i = 0; i < 300; ++i) {
      if (::waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = 0;
        return status;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return -1;
  }

 private:
  fs::path dir_;
  pid_t pid_ = 0;
};

// serve --listen: /health, POST /detect with an image's bytes (the same scores as detect; a
// corrupt image 422, an empty body 400), /metrics counting them; SIGTERM exits 0.
TEST_F(Pipeline, ServeOverHttpOnLocalhost) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path dir = testkit::temp_dir("serve_http");
  ServeProcess service(model(), dir, {});
  const int port = service.port();
  ASSERT_GT(port, 0) << read_text_file(dir / "err.txt");
  httplib::Client client("127.0.0.1", port);
  client.set_read_timeout(120);
  auto health = client.Get("/health");
  ASSERT_TRUE(health) << "no answer";
  EXPECT_EQ(health->status, 200);
  EXPECT_EQ(nlohmann::json::parse(health->body)["status"], "ok");
  EXPECT_TRUE(nlohmann::json::parse(health->body)["models"].contains("model")) << health->body;

  const fs::path image = obj() / "test" / "Missing" / "1.png";
  auto res = client.Post("/detect?id=7&name=Missing/1.png", read_text_file(image), "image/png");
  ASSERT_TRUE(res);
  EXPECT_EQ(res->status, 200) << res->body;
  const auto served = nlohmann::json::parse(res->body);
  EXPECT_EQ(served["id"], "7");
  EXPECT_EQ(served["name"], "Missing/1.png");
  auto bad = client.Post("/detect?id=8", std::string("\x89PNG\r\n\x1a\n garbage"), "image/png");
  ASSERT_TRUE(bad);
  EXPECT_EQ(bad->status, 422) << bad->body;
  EXPECT_TRUE(nlohmann::json::parse(bad->body)["error"].is_string()) << bad->body;
  auto empty = client.Post("/detect", std::string(), "image/png");
  ASSERT_TRUE(empty);
  EXPECT_EQ(empty->status, 400);
  auto metrics = client.Get("/metrics");
  ASSERT_TRUE(metrics);
  const auto m = nlohmann::json::parse(metrics->body);
  EXPECT_EQ(m["requests"]["received"], 3) << m.dump();
  EXPECT_EQ(m["requests"]["scored"], 1) << m.dump();
  EXPECT_EQ(m["latency_ms"]["request"]["count"], 1) << m.dump();
  EXPECT_EQ(m["models"]["model"]["requests"]["received"], 2) << "the empty body never reached a model: " << m.dump();

  const int status = service.stop();
  ASSERT_GE(status, 0) << "still running 30 s after SIGTERM";
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  EXPECT_NE(read_text_file(dir / "err.txt").find("serve: stopped"), std::string::npos) << read_text_file(dir / "err.txt");

  const auto r = run_cli({"--quiet", "detect", "--model", model().string(), "--images", image.string(), "--out",
                          (dir / "detect").string()}, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto detected = read_json(dir / "detect" / "results.json")["images"][0];
  expect_same_score(served, detected, "served over HTTP and detected");
}

// Localising the next query while the current one is scored gives the same results.
TEST_F(Pipeline, OverlappedLocalisationGivesTheSameResults) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  std::vector<fs::path> paths;
  std::vector<std::string> names;
  for (const char* type : {"good", "Burrs", "Missing", "Stains"}) {
    paths.push_back(obj() / "test" / type / "1.png");
    names.push_back(std::string(type) + "/1.png");
  }
  std::vector<std::vector<pipeline::Detection>> runs;
  for (const bool overlap : {false, true}) {
    pipeline::DetectorOptions o;
    o.overlap_localisation = overlap;
    pipeline::Detector detector(testkit::context(), model(), o);
    runs.push_back(detector.detect(paths, names));
  }
  for (std::size_t i = 0; i < paths.size(); ++i) {
    ASSERT_TRUE(runs[0][i].scored && runs[1][i].scored) << names[i];
    EXPECT_EQ(runs[0][i].pose.status, runs[1][i].pose.status) << names[i];
    if (runs[0][i].pose.status == "refined")  // see expect_same_score
      EXPECT_NEAR(runs[0][i].map.score, runs[1][i].map.score, kRefinedTolerance * runs[1][i].map.score) << names[i];
    else
      EXPECT_EQ(runs[0][i].map.score, runs[1][i].map.score) << names[i];
  }
}

// A burst larger than the queue: with --queue 1 at most two requests are in the service (one
// scored, one waiting); the others are turned away at once with 503 and Retry-After, and
// every request gets an answer.
TEST_F(Pipeline, ServeTurnsAwayWhatItsQueueCannotHold) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path dir = testkit::temp_dir("serve_busy");
  ServeProcess service(model(), dir, {"--queue", "1"});
  const int port = service.port();
  ASSERT_GT(port, 0) << read_text_file(dir / "err.txt");
  const std::string png = read_text_file(obj() / "test" / "good" / "2.png");
  constexpr int kClients = 8;
  std::vector<int> status(kClients, 0);
  std::vector<bool> retry_after(kClients, false);
  std::latch start(kClients);
  std::vector<std::thread> clients;
  for (int c = 0; c < kClients; ++c)
    clients.emplace_back([&, c] {
      httplib::Client client("127.0.0.1", port);
      client.set_read_timeout(300);
      start.arrive_and_wait();
      if (auto res = client.Post("/detect?id=" + std::to_string(c), png, "image/png")) {
        status[std::size_t(c)] = res->status;
        retry_after[std::size_t(c)] = res->has_header("Retry-After");
      }
    });
  for (std::thread& t : clients) t.join();
  int ok = 0, busy = 0;
  for (int c = 0; c < kClients; ++c) {
    EXPECT_TRUE(status[std::size_t(c)] == 200 || status[std::size_t(c)] == 503) << c << ": " << status[std::size_t(c)];
    ok += status[std::size_t(c)] == 200;
    if (status[std::size_t(c)] == 503) {
      ++busy;
      EXPECT_TRUE(retry_after[std::size_t(c)]) << c;
    }
  }
  EXPECT_GE(ok, 1);
  EXPECT_GE(busy, 1) << "8 simultaneous requests, room for 2";
  EXPECT_EQ(ok + busy, kClients) << "a request got no answer";
  EXPECT_EQ(service.stop(), 0);
}

TEST(Verdict, ThresholdMapsToOneHalfAndClampsTheScore) {
  const pipeline::ScoreScale s{0.2, pipeline::default_score_span(0.2)};
  EXPECT_DOUBLE_EQ(s.pred_score(0.2), 0.5);
  EXPECT_DOUBLE_EQ(s.pred_score(0.0), 0.0);
  EXPECT_DOUBLE_EQ(s.pred_score(0.4), 1.0);
  EXPECT_DOUBLE_EQ(s.pred_score(0.1), 0.25);
  EXPECT_DOUBLE_EQ(s.pred_score(9.0), 1.0);
  EXPECT_DOUBLE_EQ(s.normalised(0.6), 1.5);
  EXPECT_TRUE(s.anomalous(0.2));
  EXPECT_FALSE(s.anomalous(0.19999));
  EXPECT_DOUBLE_EQ(pipeline::default_score_span(0.0), 1.0);
}

TEST_F(Pipeline, BenchPrintsStageTimings) {
  ASSERT_EQ(train_->exit_code, 0) << train_->output;
  const fs::path out = *root_ / "bench.json";
  auto r = run_cli({"bench", "--data", obj().string(), "--model", model().string(), "--out", out.string(), "--queries", "3",
                    "--warmup", "1"}, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto j = read_json(out);
  for (const char* stage : {"localize", "render", "score", "total"}) {
    EXPECT_GT(j["per_query_ms"][stage]["mean"].get<double>(), 0.0) << stage;
    EXPECT_GE(j["per_query_ms"][stage]["p95"].get<double>(), j["per_query_ms"][stage]["median"].get<double>()) << stage;
  }
  EXPECT_TRUE(j["training"]["train"]["stage_ms_per_iteration"].is_object());
  // --warm: through splatpose::Inspector, the cold start beside the warm queries.
  r = run_cli({"--quiet", "bench", "--data", obj().string(), "--model", model().string(), "--out",
               (*root_ / "bench_warm.json").string(), "--queries", "3", "--warmup", "1", "--warm"}, 300);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto w = read_json(*root_ / "bench_warm.json");
  EXPECT_GT(w["cold_ms"]["open_model"].get<double>(), 0.0) << w.dump();
  EXPECT_GT(w["cold_ms"]["first_query"].get<double>(), 0.0) << w.dump();
  for (const char* stage : {"localize", "render", "score", "total", "call"}) {
    EXPECT_EQ(w["per_query_ms"][stage]["n"].get<int>(), 3) << stage << ": " << w.dump();
    EXPECT_LE(w["per_query_ms"][stage]["p50"].get<double>(), w["per_query_ms"][stage]["p99"].get<double>()) << stage;
  }
  // The device passes of the render and the scorer, each inside its stage's wall time
  // (over the same queries: both are recorded only for scored ones).
  if (!testkit::context().info().timestamps) GTEST_SKIP() << "device has no timestamps";
  for (const std::string stage : {"render", "score"}) {
    double gpu = 0;
    int passes = 0;
    for (const auto& [key, v] : j["per_query_ms"].items())
      if (key.rfind(stage + ".gpu.", 0) == 0) {
        gpu += v["mean"].get<double>();
        ++passes;
      }
    EXPECT_GE(passes, stage == "render" ? 3 : 4) << stage;
    EXPECT_GT(gpu, 0.0) << stage;
    EXPECT_LE(gpu, j["per_query_ms"][stage]["mean"].get<double>() * 1.01) << stage;
  }
  EXPECT_TRUE(j["per_query_ms"].contains("render.gpu.composite"));
  EXPECT_TRUE(j["per_query_ms"].contains("score.gpu.pointwise"));
}

// Which localisations refinement takes on in each mode: auto only where PnP failed or kept
// fewer than kFewInliers inliers; never a pose that failed, was given or is refined already.
TEST(PoseRefinement, WhichPosesEachModeRefines) {
  auto loc = [](const std::string& status, int inliers) {
    sfm::Localization l;
    l.status = status;
    l.inliers = inliers;
    return l;
  };
  using pipeline::RefineMode;
  const int few = pipeline::kFewInliers;
  EXPECT_TRUE(pipeline::wants_refinement(loc("fallback", 0), RefineMode::automatic));
  EXPECT_TRUE(pipeline::wants_refinement(loc("pnp", few - 1), RefineMode::automatic));
  EXPECT_FALSE(pipeline::wants_refinement(loc("pnp", few), RefineMode::automatic));
  EXPECT_TRUE(pipeline::wants_refinement(loc("pnp", few), RefineMode::always));
  for (const char* status : {"pnp", "fallback"}) EXPECT_FALSE(pipeline::wants_refinement(loc(status, 0), RefineMode::never));
  for (RefineMode mode : {RefineMode::automatic, RefineMode::always})
    for (const char* status : {"failed", "given", "refined"})
      EXPECT_FALSE(pipeline::wants_refinement(loc(status, 0), mode)) << status;
  EXPECT_EQ(pipeline::parse_refine_mode("always"), RefineMode::always);
  EXPECT_EQ(pipeline::parse_refine_mode("sometimes"), std::nullopt);
  // The second round's limit: twice the worst held-out fit, none without held-out views.
  EXPECT_EQ(pipeline::pose_loss_limit({}), std::nullopt);
  EXPECT_DOUBLE_EQ(pipeline::pose_loss_limit({0.01, 0.03, 0.02}).value(), 0.06);
  EXPECT_DOUBLE_EQ(pipeline::pose_loss_limit({0.01}, 3.0).value(), 0.03);
}

TEST(PipelineErrors, ModelWithoutModelJsonIsOneLine) {
  const fs::path dir = testkit::temp_dir("pipeline_errors");
  fs::create_directories(dir / "model");
  auto r = run_cli({"detect", "--model", (dir / "model").string(), "--images", dir.string(), "--out", (dir / "o").string()});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_EQ(count_lines(r.output), 1) << r.output;
  EXPECT_FALSE(fs::exists(dir / "o" / "results.json"));
  { std::ofstream(dir / "model" / "model.json") << "{\"format\": \"splatpose-model-1\", \"object\": 3"; }
  r = run_cli({"eval", "--data", dir.string(), "--model", (dir / "model").string(), "--out", (dir / "o").string()});
  EXPECT_EQ(r.exit_code, 1) << r.output;
}

TEST(PipelineErrors, ModelJsonRoundTripAndCorruption) {
  const fs::path dir = testkit::temp_dir("model_json");
  pipeline::ModelInfo info;
  info.object = "x";
  info.data = "/data/x";
  info.camera = Intrinsics::from_fov_x(0.69, 64, 48);
  info.iterations = 7;
  info.sfm_references = {"train/good/0.png"};
  info.holdout_references = {"train/good/1.png"};
  info.threshold = 0.25;
  info.threshold_rule = "rule";
  info.holdout_scores = {0.2};
  info.json_extra = R"({"a": 1})";
  info.score_span = 0.7;
  info.tool_version = "9.8.7";
  info.backbone = "efficientnet_b4";
  info.weights_sha256 = std::string(64, 'a');
  info.holdout_pose_losses = {0.015};
  info.pose_loss_limit = 0.03;
  info.map.colour_metric = {1.5f, 0.25f, -0.125f, 0.25f, 3.0f, 0.5f, -0.125f, 0.5f, 0.75f};
  pipeline::write_model_info(dir, info);
  const pipeline::ModelInfo back = pipeline::read_model_info(dir);
  EXPECT_EQ(back.holdout_pose_losses, info.holdout_pose_losses);
  EXPECT_EQ(back.pose_loss_limit, info.pose_loss_limit);
  EXPECT_DOUBLE_EQ(back.score_span, 0.7);
  EXPECT_EQ(back.tool_version, "9.8.7");
  EXPECT_EQ(back.backbone, "efficientnet_b4");
  EXPECT_EQ(back.weights_sha256, info.weights_sha256);
  EXPECT_EQ(back.camera.width, 64);
  EXPECT_DOUBLE_EQ(back.camera.fx, info.camera.fx);
  EXPECT_EQ(back.holdout_references, info.holdout_references);
  EXPECT_DOUBLE_EQ(*back.threshold, 0.25);
  EXPECT_EQ(back.map, info.map) << "a new model records the current map, its colour metric included";

  // A model.json from before the colour term reads with the map it was calibrated with.
  std::string text = read_text_file(dir / "model.json");
  const std::size_t at = text.find("  \"scorer\"");
  ASSERT_NE(at, std::string::npos) << text;
  std::string old = text;
  old.erase(at, old.find('\n', old.find('}', at)) - at + 1);
  { std::ofstream(dir / "model.json") << old; }
  EXPECT_EQ(pipeline::read_model_info(dir).map, (scoring::MapOptions{.colour_weight = 0.0f, .subtract_p90 = false}))
      << old;
  // ... and, from before provenance and the score span, as MobileNetV2 with span 2 x threshold.
  {
    nlohmann::json older = nlohmann::json::parse(old);
    older.erase("version");
    older.erase("score_span");
    older.erase("pose_refinement");
    write_text_atomically(dir / "model.json", older.dump(2));
    const pipeline::ModelInfo o = pipeline::read_model_info(dir);
    nlohmann::json no_metric = nlohmann::json::parse(text);
    no_metric["scorer"].erase("colour_metric");
    write_text_atomically(dir / "model.json", no_metric.dump(2));
    EXPECT_EQ(pipeline::read_model_info(dir).map.colour_metric, scoring::kDeltaE76Metric)
        << "a model from before the colour metric is scored with Delta E 1976, as it was calibrated";
    no_metric["scorer"]["colour_metric"] = {1, 0, 0, 0, -1, 0, 0, 0, 1};
    write_text_atomically(dir / "model.json", no_metric.dump(2));
    try {
      pipeline::read_model_info(dir);
      FAIL() << "indefinite colour metric accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("model.json"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("colour metric"), std::string::npos) << e.what();
    }
    EXPECT_TRUE(o.holdout_pose_losses.empty());
    EXPECT_FALSE(o.pose_loss_limit.has_value()) << "a model from before the limit refines in one round";
    EXPECT_EQ(o.backbone, "mobilenet_v2");
    EXPECT_TRUE(o.weights_sha256.empty());
    EXPECT_DOUBLE_EQ(o.score_span, 0.5);
    nlohmann::json unknown = nlohmann::json::parse(text);
    unknown["scorer"]["backbone"] = "resnet50";
    write_text_atomically(dir / "model.json", unknown.dump(2));
    try {
      pipeline::read_model_info(dir);
      FAIL() << "unknown backbone accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("unknown backbone 'resnet50'"), std::string::npos) << e.what();
    }
  }
  std::string bad = text;
  bad.insert(bad.find("\"colour_weight\": ") + 17, "-");
  { std::ofstream(dir / "model.json") << bad; }
  try {
    pipeline::read_model_info(dir);
    FAIL() << "negative colour weight accepted: " << bad;
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("colour weight"), std::string::npos) << e.what();
  }
  { std::ofstream(dir / "model.json") << "[1, 2"; }
  try {
    pipeline::read_model_info(dir);
    FAIL() << "corrupt model.json accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("model.json"), std::string::npos) << e.what();
  }
}

TEST(PipelineErrors, TrainRefusesAFolderThatIsNotAModel) {
  const fs::path dir = testkit::temp_dir("not_a_model");
  fs::create_directories(dir / "photos");
  { std::ofstream(dir / "photos" / "notes.txt") << "keep me"; }
  auto r = run_cli({"--quiet", "train", "--data", (dir / "no-such-object").string(), "--out", (dir / "photos").string(),
                    "--iterations", "5"});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("is not empty and holds no splatpose model"), std::string::npos) << r.output;
  EXPECT_EQ(count_lines(r.output), 1) << r.output;
  EXPECT_EQ(read_text_file(dir / "photos" / "notes.txt"), "keep me");
  EXPECT_FALSE(fs::exists(dir / "photos" / "sparse"));
}

TEST(PipelineErrors, MissingColmapStopsTrainWithItsName) {
  const fs::path dir = testkit::temp_dir("no_colmap");
  auto s = run_cli({"synth", "--out", (dir / "obj").string(), "--preset", "tiny", "--queries", "0"}, 300);
  ASSERT_EQ(s.exit_code, 0) << s.output;
  auto r = run_cli({"--quiet", "train", "--data", (dir / "obj").string(), "--out", (dir / "model").string(), "--colmap",
                    "/nonexistent/colmap", "--iterations", "5"});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("/nonexistent/colmap"), std::string::npos) << r.output;
  EXPECT_EQ(count_lines(r.output), 1) << r.output;
  EXPECT_FALSE(fs::exists(dir / "model" / "model.json"));
}

// A COLMAP failure names its log, the log is there, and the folder it leaves is still one
// train may write into.
TEST(PipelineErrors, FailedColmapKeepsItsLogAndTheFolderReusable) {
  const fs::path dir = testkit::temp_dir("failing_colmap");
  auto s = run_cli({"synth", "--out", (dir / "obj").string(), "--preset", "tiny", "--queries", "0"}, 300);
  ASSERT_EQ(s.exit_code, 0) << s.output;
  const fs::path fail = dir / "fail.sh";
  write_text_atomically(fail, "#!/bin/sh\necho 'F1220 sqlite.cc:1] database is locked'\nexit 3\n");
  fs::permissions(fail, fs::perms::owner_all);
  for (int attempt = 0; attempt < 2; ++attempt) {
    auto r = run_cli({"--quiet", "train", "--data", (dir / "obj").string(), "--out", (dir / "model").string(), "--colmap",
                      fail.string(), "--iterations", "5"});
    EXPECT_EQ(r.exit_code, 1) << r.output;
    EXPECT_EQ(count_lines(r.output), 1) << r.output;
    const fs::path log = dir / "model" / "sparse.colmap.log";
    EXPECT_NE(r.output.find(log.string()), std::string::npos) << r.output;
    EXPECT_NE(read_text_file(log).find("database is locked"), std::string::npos);
    EXPECT_FALSE(fs::exists(dir / "model" / "model.json"));
  }
}

// NeRF-synthetic names its poses transforms_train.json: train reads and records that file
// (the run's identity for --resume) as it does transforms.json.
TEST(PipelineInit, TrainsFromTransformsTrainJson) {
  const fs::path dir = testkit::temp_dir("nerf_names");
  auto s = run_cli({"--quiet", "synth", "--out", (dir / "obj").string(), "--preset", "tiny", "--queries", "0"}, 300);
  ASSERT_EQ(s.exit_code, 0) << s.output;
  fs::rename(dir / "obj" / "transforms.json", dir / "obj" / "transforms_train.json");
  auto r = run_cli({"--quiet", "train", "--data", (dir / "obj").string(), "--out", (dir / "model").string(), "--iterations",
                    "10"}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json run = read_json(dir / "model" / "sfm_done.json")["run"];
  EXPECT_TRUE(run.contains("transforms_train.json")) << run.dump();
}

// A COLMAP sparse model (sparse/0, as colmap mapper writes it) poses the references in
// images/: train reads it and records images.txt as the run's poses file, and the model's
// camera is the one transforms.json gave.
TEST(PipelineInit, TrainsFromAColmapSparseModel) {
  const fs::path dir = testkit::temp_dir("colmap_input");
  auto s = run_cli({"--quiet", "synth", "--out", (dir / "obj").string(), "--preset", "tiny", "--queries", "0"}, 300);
  ASSERT_EQ(s.exit_code, 0) << s.output;
  const MadSimObject truth = open_madsim(dir / "obj");
  const Intrinsics& k = truth.intrinsics;
  testkit::write_colmap_model(truth, dir / "obj" / "sparse" / "0", "PINHOLE", 1, {k.fx, k.fy, k.cx, k.cy}, true);
  fs::remove(dir / "obj" / "transforms.json");
  fs::remove_all(dir / "obj" / "train");
  auto r = run_cli({"--quiet", "train", "--data", (dir / "obj").string(), "--out", (dir / "model").string(), "--iterations",
                    "10"}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json run = read_json(dir / "model" / "sfm_done.json")["run"];
  EXPECT_TRUE(run.contains("images.bin")) << run.dump();
  const nlohmann::json camera = read_json(dir / "model" / "model.json")["camera"];
  EXPECT_NEAR(camera["fx"].get<double>() / camera["width"].get<double>(), k.fx / k.width, 1e-9) << camera.dump();
  EXPECT_NEAR(camera["cx"].get<double>() / camera["width"].get<double>(), k.cx / k.width, 1e-9) << camera.dump();
}

// A camera with lens distortion (transforms.json's k1 k2 p1, nerfstudio's OPENCV camera):
// train undoes it on the references and records it in model.json; detect and localize
// undo it on the queries.
TEST(PipelineInit, TrainsAndDetectsThroughALensDistortion) {
  const fs::path dir = testkit::temp_dir("lens_input");
  auto s = run_cli({"--quiet", "synth", "--out", (dir / "obj").string(), "--preset", "tiny", "--queries", "1"}, 300);
  ASSERT_EQ(s.exit_code, 0) << s.output;
  const MadSimObject pinhole = open_madsim(dir / "obj");
  const Distortion lens{-0.08, 0.01, 0, 0.001, 0};
  for (const ReferenceView& v : pinhole.references)
    write_png(v.image_path, testkit::distort_with_opencv(read_image(v.image_path), pinhole.intrinsics, lens));
  for (const QueryImage& q : pinhole.queries)
    write_png(q.image_path, testkit::distort_with_opencv(to_rgb_over(read_image(q.image_path)), pinhole.intrinsics, lens));
  nlohmann::json doc = read_json(dir / "obj" / "transforms.json");
  doc.update({{"k1", lens.k1}, {"k2", lens.k2}, {"p1", lens.p1}});
  write_text_atomically(dir / "obj" / "transforms.json", doc.dump());
  auto r = run_cli({"--quiet", "train", "--data", (dir / "obj").string(), "--out", (dir / "model").string(), "--iterations",
                    "10"}, 600);
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json camera = read_json(dir / "model" / "model.json")["camera"];
  ASSERT_TRUE(camera.contains("distortion")) << camera.dump();
  EXPECT_EQ(camera["distortion"]["k1"].get<double>(), lens.k1);
  EXPECT_EQ(pipeline::read_model_info(dir / "model").distortion, lens);
  const std::string query = pinhole.queries.front().image_path.string();
  auto d = run_cli({"--quiet", "detect", "--model", (dir / "model").string(), "--images", query, "--out",
                    (dir / "detect").string()}, 300);
  EXPECT_EQ(d.exit_code, 0) << d.output;
  auto l = run_cli({"--quiet", "localize", "--model", (dir / "model").string(), "--images", query, "--out",
                    (dir / "poses.json").string()}, 300);
  EXPECT_EQ(l.exit_code, 0) << l.output;
  auto c = run_cli({"--quiet", "localize", "--model", (dir / "model").string(), "--images", query, "--out",
                    (dir / "poses2.json").string(), "--localizer", "colmap"}, 300);
  EXPECT_EQ(c.exit_code, 1) << c.output;
  EXPECT_NE(c.output.find("lens distortion: localise in process"), std::string::npos) << c.output;
}

// The tiny preset at its 96 px gives SIFT a few dozen keypoints per view: SfM triangulates a
// handful of points or none (and COLMAP 3.8 then aborts in bundle adjustment). The poses
// are known, so train still makes a model, from random points in the part's bound, and
// says so in model.json.
TEST(PipelineInit, TooFewSfmPointsStartFromRandomPoints) {
  for (const char* seed : {"1", "2", "3"}) {
    const fs::path dir = testkit::temp_dir(std::string("few_points_") + seed);
    auto s = run_cli({"--quiet", "synth", "--out", (dir / "obj").string(), "--preset", "tiny", "--queries", "0", "--seed",
                      seed}, 300);
    ASSERT_EQ(s.exit_code, 0) << s.output;
    auto r = run_cli({"train", "--data", (dir / "obj").string(), "--out", (dir / "model").string(), "--iterations", "20",
                      "--seed", seed}, 600);
    ASSERT_EQ(r.exit_code, 0) << "seed " << seed << ": " << r.output;
    const nlohmann::json reports = read_json(dir / "model" / "model.json")["reports"];
    const nlohmann::json& init = reports["init"];
    ASSERT_LT(init["framed_points"].get<int>(), 100) << "seed " << seed << ": the tiny preset now triangulates well; "
                                                     << "this test needs an object that does not";
    EXPECT_EQ(init["source"], "random") << init.dump();
    EXPECT_GT(init["bound"]["radius"].get<double>(), 0) << init.dump();
    EXPECT_NE(r.output.find("random points in the part's bound"), std::string::npos) << r.output;
    EXPECT_TRUE(fs::exists(dir / "model" / "sparse" / "colmap.log"));
    EXPECT_FALSE(fs::exists(dir / "model" / "sparse.colmap.log")) << "the log belongs in the finished model";
    // On a CPU device (lavapipe) the quick schedule is the default, on a GPU the reference
    // one; a flag given wins either way.
    const nlohmann::json run = read_json(dir / "model" / "sfm_done.json")["run"];
    if (r.output.find("schedule: quick (the default on a CPU device)") != std::string::npos) {
      EXPECT_EQ(run["densification"][0], 200) << run.dump();
      EXPECT_EQ(run["densification"][2], 200) << run.dump();
      EXPECT_EQ(run["--sh-interval"], 250) << run.dump();
    } else {
      EXPECT_NE(r.output.find("schedule: reference (the default on a GPU)"), std::string::npos) << r.output;
      EXPECT_EQ(run["densification"][0], 500) << run.dump();
    }
    EXPECT_EQ(reports["train"]["iterations"], 20);
  }
}

TEST(ResultsJson, PosesJsonUsesBlenderCameraToWorld) {
  Transforms gt;
  Pose truth;
  truth.R = Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, -0.5).normalized()).toRotationMatrix();
  truth.t = Eigen::Vector3d(0.3, -0.2, 4.0);
  gt.frames.push_back({"test/good/3.png", blender_c2w_from_pose(truth)});
  sfm::Localization l;
  l.status = "pnp";
  l.inliers = 42;
  l.cam_from_world = gt.frames[0].pose();
  sfm::Localization bad;
  bad.status = "failed";
  bad.message = "blank image";
  const fs::path out = testkit::temp_dir("poses") / "poses.json";
  pipeline::write_poses_json(out, {gt.frames[0].file_path, "x.png"}, {l, bad});
  const auto j = nlohmann::json::parse(read_text_file(out));
  ASSERT_EQ(j["images"].size(), 2u);
  const auto& e = j["images"][0];
  EXPECT_EQ(e["name"], gt.frames[0].file_path);
  EXPECT_EQ(e["status"], "pnp");
  EXPECT_EQ(e["inliers"], 42);
  for (int r = 0; r < 4; ++r)
    for (int c = 0; c < 4; ++c) EXPECT_NEAR(e["transform_matrix"][r][c].get<double>(), gt.frames[0].c2w_blender(r, c), 1e-9);
  const Eigen::Quaterniond q(e["cam_from_world"]["q"][0].get<double>(), e["cam_from_world"]["q"][1].get<double>(),
                             e["cam_from_world"]["q"][2].get<double>(), e["cam_from_world"]["q"][3].get<double>());
  Pose p;
  p.R = q.toRotationMatrix();
  EXPECT_LT(rotation_error_deg(p, l.cam_from_world), 1e-6);
  EXPECT_NEAR(e["cam_from_world"]["t"][2].get<double>(), l.cam_from_world.t.z(), 1e-9);
  EXPECT_EQ(j["images"][1]["status"], "failed");
  EXPECT_TRUE(j["images"][1]["transform_matrix"].is_null());
  EXPECT_EQ(j["images"][1]["message"], "blank image");
}

}  // namespace
