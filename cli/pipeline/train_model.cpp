#include "cli/pipeline/train_model.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/core/json_text.hpp"
#include "engine/core/folder_lock.hpp"
#include "engine/core/json_number.hpp"
#include "engine/dataset/madsim.hpp"
#include "cli/pipeline/detector.hpp"
#include "cli/pipeline/evaluate.hpp"
#include "engine/render/renderer.hpp"
#include "scoring/anomaly_map.hpp"
#include "scoring/cnn/reference_cnn.hpp"
#include "engine/splat/ply.hpp"
#include "engine/train/object_bound.hpp"
#include "scoring/metrics/report.hpp"
#include "scoring/scorer.hpp"

namespace splatpose::pipeline {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

namespace {

constexpr const char* kStagingName = ".new";  // OUT/.new: a model being trained to replace OUT's
constexpr const char* kSfmMarkerName = "sfm_done.json";
constexpr const char* kCheckpointName = "checkpoint";

struct Split {
  std::vector<int> sfm, holdout;
};

std::string fnv1a_hex(std::string_view bytes) {
  std::uint64_t h = 1469598103934665603ull;
  for (unsigned char c : bytes) h = (h ^ c) * 1099511628211ull;
  char out[17];
  std::snprintf(out, sizeof out, "%016llx", static_cast<unsigned long long>(h));
  return out;
}

// What a run's SfM and checkpoint were made from: the data (transforms.json's bytes, each
// reference image's name, size and modification time) and the options that shape the
// model. --resume continues only a run with the same identity; --iterations may differ.
json run_identity(const MadSimObject& full, const TrainModelOptions& o, std::optional<int> train_size) {
  std::string images;
  for (const ReferenceView& r : full.references) {
    std::error_code ec;
    const auto size = fs::file_size(r.image_path, ec);
    const auto mtime = fs::last_write_time(r.image_path, ec).time_since_epoch().count();
    images += r.name + '\n' + std::to_string(size) + '\n' + std::to_string(mtime) + '\n';
  }
  const train::TrainOptions& t = o.train;
  return json{{full.poses_file.filename().string(), fnv1a_hex(read_text_file(full.poses_file))},
              {"reference images", fnv1a_hex(images)},
              {"--size", train_size ? *train_size : 0},
              {"--seed", t.seed},
              {"--ref-fraction", o.ref_fraction},
              {"--init", o.init},
              {"densification", {t.densify_from, t.densify_until, t.densify_interval, t.grad_threshold,
                                 t.absolute_gradient}},
              {"--sh-interval", t.sh_interval}};
}

// The first entry of `now` that `before` lacks or holds differently ("" if none).
std::string first_difference(const json& before, const json& now) {
  for (const auto& [key, value] : now.items())
    if (!before.is_object() || !before.contains(key) || before[key] != value) return key;
  return "";
}

// Held-out good views calibrate the threshold; they stay out of SfM and 3DGS so their
// scores are those of unseen views. With a reference fraction below 1 the unused views
// are the natural hold-out; otherwise 1 in 20 views (2..10) is kept back.
Split split_references(int count, double fraction, std::uint64_t seed) {
  Split s;
  s.sfm = train::choose_reference_subset(count, fraction, seed);
  std::vector<int> pool;
  if (int(s.sfm.size()) < count) {
    std::vector<bool> used(count, false);
    for (int i : s.sfm) used[i] = true;
    for (int i = 0; i < count; ++i)
      if (!used[i]) pool.push_back(i);
  } else {
    pool = s.sfm;
  }
  const int wanted = int(s.sfm.size()) < count ? std::min<int>(10, pool.size())
                                                : (count >= 20 ? std::clamp(count / 20, 2, 10) : 0);
  for (int k = 0; k < wanted; ++k) s.holdout.push_back(pool[std::size_t((k + 0.5) * pool.size() / wanted)]);
  if (int(s.sfm.size()) == count) {
    std::vector<int> kept;
    std::set_difference(s.sfm.begin(), s.sfm.end(), s.holdout.begin(), s.holdout.end(), std::back_inserter(kept));
    s.sfm = kept;
  }
  return s;
}

json sfm_report_json(const sfm::SfmReport& r) {
  return {{"points", r.points},          {"mean_reprojection_px", r.mean_reprojection_px},
          {"mean_track_length", r.mean_track_length}, {"extract_ms", r.extract_ms},
          {"match_ms", r.match_ms},      {"triangulate_ms", r.triangulate_ms}, {"total_ms", r.total_ms}};
}

sfm::SfmReport sfm_report_from_json(const json& j, const fs::path& file) {
  sfm::SfmReport r;
  r.points = json_integer<std::size_t>(j.at("points"), file, "report points");
  r.mean_reprojection_px = j.at("mean_reprojection_px").get<double>();
  r.mean_track_length = j.at("mean_track_length").get<double>();
  r.extract_ms = j.at("extract_ms").get<double>();
  r.match_ms = j.at("match_ms").get<double>();
  r.triangulate_ms = j.at("triangulate_ms").get<double>();
  r.total_ms = j.at("total_ms").get<double>();
  return r;
}

std::vector<train::BoundCamera> bound_cameras(const std::vector<train::TrainingView>& views) {
  std::vector<train::BoundCamera> cameras;
  for (const auto& v : views) cameras.push_back({v.cam_from_world, v.camera});
  return cameras;
}

// Fewer SfM points than this where the references look, and 3DGS starts from random points
// instead (the 3DGS paper's initialisation for synthetic scenes): the poses are known, so
// training goes on, but the model.json says so.
constexpr std::size_t kMinInitPoints = 100;
constexpr std::size_t kRandomInitPoints = 100000;

struct InitialModel {
  splat::GaussianModel model;
  json record;  // model.json's reports.init: where the Gaussians came from
};

// The colour term's metric (scoring::ColourErrorMoment): the whitening of the model's own
// colour error, photo against render at the known pose, over every 4th training view and
// every held-out view. The held-out views alone (unseen views, 2..10 of them) are too few
// for a stable estimate; the training views show the same error structure from many more
// directions. Measured in scoring/README.md.
scoring::ColourMetric colour_metric_at_good_views(const gpu::Context& ctx, const splat::GaussianModel& model,
                                                  const MadSimObject& object, const Split& split, float sigma) {
  const auto start = std::chrono::steady_clock::now();
  render::DeviceModel device_model(ctx);
  device_model.upload(model);
  render::Renderer renderer(ctx);
  const scoring::InputSpec unit{kMapSize, {0, 0, 0}, {1, 1, 1}};  // RGB in [0, 1] at the map's size
  scoring::ColourErrorMoment moment;
  auto add = [&](int i) {
    const ReferenceView& r = object.references[i];
    const Image render = renderer.render(device_model, object.intrinsics, r.cam_from_world).rgb;
    moment.add(scoring::lab_difference(scoring::prepare_input(load_rgb(object, r.image_path), unit),
                                       scoring::prepare_input(render, unit), sigma));
  };
  int views = 0;
  for (std::size_t k = 0; k < split.sfm.size(); k += 4, ++views) add(split.sfm[k]);
  for (int i : split.holdout) add(i);
  const scoring::ColourMetric metric = moment.whitening();
  spdlog::info("colour metric from the model's error at {} training and {} held-out views in {:.1f} s", views,
               split.holdout.size(),
               std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  return metric;
}

// 3DGS from the SfM points, with two guards the reference's COLMAP input did not need:
// points that most references do not frame (mis-triangulated, far from the part) are
// dropped, and initial scales are capped at 3x the median 3-NN distance, so a few isolated
// points do not start as Gaussians wider than the object that fog every view.
InitialModel initial_model(const std::string& init, const fs::path& sparse, const std::vector<train::TrainingView>& views,
                           std::uint64_t seed, const fs::path& poses_file) {
  if (init != "sfm" && init != "random") throw Error("--init must be 'sfm' or 'random', not '" + init + "'");
  const std::vector<train::BoundCamera> cameras = bound_cameras(views);
  InitialModel out;
  // The framed SfM points start 3DGS (--init sfm) or, for a random start, place the part
  // when the cameras' axes are parallel.
  sfm::SparsePoints framed;
  const sfm::SparsePoints points = sfm::read_sparse_points(sparse);
  for (std::size_t i : train::points_framed_by_most(cameras, points.xyz)) {
    framed.xyz.push_back(points.xyz[i]);
    framed.rgb.push_back(points.rgb[i]);
  }
  out.record["sfm_points"] = points.xyz.size();
  out.record["framed_points"] = framed.xyz.size();
  if (init == "sfm") {
    if (framed.xyz.size() < points.xyz.size())
      spdlog::info("3DGS init: {} of {} SfM points lie outside most reference frames, dropped",
                   points.xyz.size() - framed.xyz.size(), points.xyz.size());
    if (framed.xyz.size() >= kMinInitPoints) {
      out.model = train::init_from_points(framed.xyz, framed.rgb);
      std::vector<float> s = out.model.log_scales;
      std::nth_element(s.begin(), s.begin() + std::ptrdiff_t(s.size() / 2), s.end());
      const float cap = s[s.size() / 2] + std::log(3.0f);
      for (float& v : out.model.log_scales) v = std::min(v, cap);
      out.record["source"] = "sfm";
      return out;
    }
    spdlog::warn("3DGS init: only {} SfM points where the references look ({} needed); starting from {} random "
                 "points in the part's bound instead",
                 framed.xyz.size(), kMinInitPoints, kRandomInitPoints);
  }
  train::ObjectBound bound;
  try {
    bound = train::bound_object(cameras, framed.xyz);
  } catch (const Error& e) {
    fail_file(poses_file, std::string("the reference poses do not bound a part: ") + e.what());
  }
  out.model = train::init_random(bound.center.cast<float>(), float(bound.radius), kRandomInitPoints, seed);
  out.record["source"] = "random";
  out.record["bound"] = {{"center", {bound.center.x(), bound.center.y(), bound.center.z()}}, {"radius", bound.radius}};
  return out;
}

// What train may write into: a new or empty folder, a model it made, or an interrupted run
// of it. Anything else is refused before a file is touched.
void check_output_folder(const fs::path& out) {
  std::error_code ec;
  if (!fs::exists(out, ec)) return;
  if (!fs::is_directory(out, ec)) fail_file(out, "exists and is not a folder");
  bool empty = true, ours = false;
  for (const fs::directory_entry& e : fs::directory_iterator(out, ec)) {
    const std::string name = e.path().filename().string();
    if (name == FolderLock::lock_path(out).filename().string()) continue;
    empty = false;
    if (name == model_json_path(out).filename().string() || name == kSfmMarkerName || name == kCheckpointName ||
        name == kStagingName || name == sfm::colmap_log_path(sparse_dir(out)).filename().string())
      ours = true;
  }
  if (ec) fail_file(out, "cannot be listed (" + ec.message() + ")");
  if (!empty && !ours)
    fail_file(out, "is not empty and holds no splatpose model; train writes only into a new or empty folder "
                   "or over a model it made");
}

// A finished model in OUT stays usable until its replacement is complete: the new one is
// trained in OUT/.new (kept by --resume if interrupted) and moved in at the end.
fs::path working_folder(const fs::path& out, bool resume) {
  std::error_code ec;
  const fs::path staging = out / kStagingName;
  if (resume && fs::is_directory(staging, ec)) return staging;
  if (!fs::exists(model_json_path(out), ec) || resume) return out;
  fs::remove_all(staging, ec);  // a replacement that was interrupted and not resumed
  if (ec) fail_file(staging, "cannot be removed (" + ec.message() + ")");
  fs::create_directories(staging, ec);
  if (ec) fail_file(staging, "cannot be created (" + ec.message() + ")");
  return staging;
}

// Moves the complete model in `staging` over the one in `out`: the old model.json goes
// first (from then on OUT reads as incomplete, never as a mix), the new one last.
void replace_model(const fs::path& staging, const fs::path& out) {
  auto move = [&](const fs::path& name) {
    std::error_code ec;
    fs::remove_all(out / name, ec);
    if (ec) fail_file(out / name, "cannot be removed to make way for the new model (" + ec.message() + ")");
    fs::rename(staging / name, out / name, ec);
    if (ec) fail_file(staging / name, "cannot be moved into " + out.string() + " (" + ec.message() + ")");
  };
  std::error_code ec;
  fs::remove(model_json_path(out), ec);
  if (ec) fail_file(model_json_path(out), "cannot be removed (" + ec.message() + ")");
  // Nothing of the old model may outlive it: a stale checkpoint would be resumed later.
  for (const fs::path& old :
       {sparse_dir(out), point_cloud_path(out), view_bank_path(out), out / kSfmMarkerName, out / kCheckpointName}) {
    fs::remove_all(old, ec);
    if (ec) fail_file(old, "cannot be removed to make way for the new model (" + ec.message() + ")");
  }
  const fs::path model_json = model_json_path(staging).filename();
  std::vector<fs::path> names;
  for (const fs::directory_entry& e : fs::directory_iterator(staging))
    if (e.path().filename() != model_json) names.push_back(e.path().filename());
  for (const fs::path& name : names) move(name);
  move(model_json);
  fs::remove_all(staging, ec);
}

}  // namespace

TrainModelResult train_model(const gpu::Context& ctx, const TrainModelOptions& options) {
  // SfM and localisation work at the files' resolution (features need the detail); 3DGS
  // trains and renders at --size (the scorer sees 224 px anyway).
  check_output_folder(options.out);
  const FolderLock lock(options.out);  // a second run on OUT fails here, before touching anything
  remove_stale_temporaries(options.out, /*recursive=*/true);
  const MadSimObject full = open_madsim(options.data);
  std::optional<int> size = options.size;
  if (!size && options.max_size && std::max(full.file_width, full.file_height) > *options.max_size) size = options.max_size;
  const MadSimObject object = at_load_size(full, size);
  if (object.references.empty()) fail_file(options.data, "has no reference views");
  const Split split = split_references(int(object.references.size()), options.ref_fraction, options.train.seed);

  std::error_code ec;
  const fs::path work = working_folder(options.out, options.resume);
  if (work != options.out)
    spdlog::info("{} holds a model: training in {}, which replaces it once complete", options.out.string(), work.string());
  // A new run must not leave an older model.json claiming the new files, nor an older
  // view bank (never used for another model, but rendered again by every later process).
  fs::remove(model_json_path(work), ec);
  fs::remove(view_bank_path(work), ec);

  std::vector<std::string> sfm_names;
  for (int i : split.sfm) sfm_names.push_back(object.references[i].name);

  TrainModelResult result;
  const fs::path sfm_marker = work / kSfmMarkerName;
  bool have_sfm = false;
  const json identity = run_identity(full, options, size);
  if (options.resume && fs::exists(sfm_marker, ec)) {
    const json j = json::parse(read_text_file(sfm_marker), nullptr, false);
    const std::string changed = j.is_object() ? first_difference(j.value("run", json()), identity) : "the file";
    if (!changed.empty())
      fail_file(sfm_marker, "the interrupted run was made with different " +
                                (changed == "the file" ? std::string("data (unreadable record)") : changed) +
                                "; --resume continues only the same data and options (drop --resume to start over)");
    try {
      if (j.value("references", std::vector<std::string>{}) == sfm_names && j.contains("report")) {
        result.sfm = sfm_report_from_json(j["report"], sfm_marker);
        have_sfm = true;
      }
    } catch (const json::exception& e) {
      fail_file(sfm_marker, std::string("missing or ill-typed field (") + e.what() + "); drop --resume to start over");
    }
    if (have_sfm) {
      spdlog::info("resume: reusing the SfM model in {}", sparse_dir(work).string());
    }
  }
  if (!have_sfm) {
    spdlog::info("SfM: {} reference views (known poses), {} held out", split.sfm.size(), split.holdout.size());
    // The poses are known: few points weaken localisation, they do not stop training.
    sfm::SfmOptions sfm_options = options.sfm;
    sfm_options.min_points = 0;
    result.sfm = sfm::build_reference_model(full, split.sfm, sparse_dir(work), sfm_options);
    if (result.sfm.points < options.sfm.min_points)
      spdlog::warn("SfM triangulated only {} points from {} reference views ({} of {} pairs verified): queries "
                   "will localise poorly (the views overlap too little, the part has little texture or the "
                   "images are small)",
                   result.sfm.points, split.sfm.size(), result.sfm.verified_pairs, result.sfm.pairs);
    // A checkpoint of another SfM model must not be resumed on top of this one.
    fs::remove_all(work / kCheckpointName, ec);
    write_text_atomically(sfm_marker, json_text(json{{"references", sfm_names},
                                           {"run", identity},
                                           {"report", sfm_report_json(result.sfm)}}));
  }
  spdlog::info("SfM: {} points, {:.2f} px mean reprojection error, {:.1f} s", result.sfm.points,
               result.sfm.mean_reprojection_px, result.sfm.total_ms / 1000);

  std::vector<train::TrainingView> views;
  views.reserve(split.sfm.size());
  for (int i : split.sfm) {
    const ReferenceView& r = object.references[i];
    views.push_back({r.name, load_rgb(object, r.image_path), object.intrinsics, r.cam_from_world});
  }

  const InitialModel initial = initial_model(options.init, sparse_dir(work), views, options.train.seed, full.poses_file);
  const splat::GaussianModel& init = initial.model;
  spdlog::info("3DGS: {} initial Gaussians ({}), {} iterations", init.size(), initial.record["source"].get<std::string>(),
               options.train.iterations);

  train::TrainOptions topt = options.train;
  topt.checkpoint_dir = work / kCheckpointName;
  topt.resume = options.resume && fs::exists(topt.checkpoint_dir, ec);
  // The loss and PSNR curve of this run (MODEL/training_curve.svg), beside any other listener.
  std::vector<double> curve_iteration;
  std::vector<metrics::Series> curve = {{"loss (L1 + D-SSIM)", {}}, {"PSNR (dB)", {}}, {"Gaussians", {}}};
  topt.on_progress = [&, user = options.train.on_progress](const train::Progress& p) {
    curve_iteration.push_back(p.iteration);
    curve[0].y.push_back(p.loss);
    curve[1].y.push_back(p.psnr);
    curve[2].y.push_back(double(p.gaussians));
    if (user) user(p);
  };
  result.train = train::train_gaussians(ctx, views, init, topt);
  if (!curve_iteration.empty())
    metrics::write_series_svg(work / "training_curve.svg", object.object_name + ": 3DGS training", "iteration",
                              curve_iteration, curve);
  splat::write_ply(point_cloud_path(work), result.train.model);
  if (result.train.interrupted) {
    result.interrupted = true;
    spdlog::warn("interrupted at iteration {}: checkpoint in {} (continue with --resume)", result.train.iterations_done,
                 topt.checkpoint_dir.string());
    return result;
  }

  ModelInfo& info = result.info;
  info.object = object.object_name;
  info.data = fs::absolute(options.data);
  info.camera = object.intrinsics;
  info.distortion = object.distortion;
  info.iterations = result.train.iterations_done;
  info.ref_fraction = options.ref_fraction;
  info.seed = options.train.seed;
  info.sfm_references = sfm_names;
  for (int i : split.holdout) info.holdout_references.push_back(object.references[i].name);
  info.tool_version = SPLATPOSE_VERSION;
  info.backbone = options.backbone;

  info.map.colour_metric = colour_metric_at_good_views(ctx, result.train.model, object, split, info.map.colour_sigma);

  if (!split.holdout.empty()) {
    DetectorOptions dopt;
    dopt.weights = options.weights;
    dopt.store_view_bank = true;  // where a held-out view needs refinement, detect need not render it again
    Detector detector(ctx, work, info, dopt);
    info.weights_sha256 = detector.weights_sha256();
    if (const std::string pinned = scoring::pinned_weights_sha256(info.backbone);
        !pinned.empty() && info.weights_sha256 != pinned)
      spdlog::warn("{} is not the pinned conversion of the {} weights (sha256 {}); the model will need these "
                   "same weights to detect",
                   detector.weights_path().string(), info.backbone, info.weights_sha256);
    std::vector<fs::path> paths;
    for (int i : split.holdout) paths.push_back(object.references[i].image_path);
    double highest = 0;
    // One view at a time, so that Ctrl-C here stops within one view; the checkpoint of the
    // finished run is on disk and --resume goes straight to this stage.
    for (std::size_t v = 0; v < paths.size(); ++v) {
      if (options.train.stop && options.train.stop->load()) {
        result.interrupted = true;
        spdlog::warn("interrupted while calibrating the threshold: the trained model is checkpointed in {} "
                     "(finish with --resume)",
                     topt.checkpoint_dir.string());
        return result;
      }
      const Detection d = detector.detect_one(paths[v], info.holdout_references[v]);
      if (!d.scored) {
        spdlog::warn("threshold: held-out view {} not scored ({})", d.name, d.error);
        continue;
      }
      info.holdout_scores.push_back(d.map.score);
      highest = std::max(highest, double(d.map.score));
      const std::optional<double> fit = detector.fit_loss(d.query, object.references[split.holdout[v]].cam_from_world);
      if (fit) info.holdout_pose_losses.push_back(*fit);
    }
    info.pose_loss_limit = pose_loss_limit(info.holdout_pose_losses);
    if (!info.holdout_scores.empty()) {
      info.threshold = options.threshold_margin * highest;
      info.score_span = default_score_span(*info.threshold);
      info.threshold_rule = std::to_string(options.threshold_margin) + " x the highest raw score of " +
                            std::to_string(info.holdout_scores.size()) +
                            " held-out good reference views (kept out of SfM and 3DGS)";
    }
  }
  if (!info.threshold) info.threshold_rule = "none: no held-out views; give detect --threshold";

  json reports;
  reports["sfm"] = sfm_report_json(result.sfm);
  reports["init"] = initial.record;
  json t;
  t["iterations"] = result.train.iterations_done;
  t["seconds"] = result.train.seconds;
  t["final_loss"] = result.train.final_loss;
  t["final_psnr"] = result.train.final_psnr;
  t["gaussians"] = result.train.model.size();
  json stages = json::object();
  for (const auto& s : result.train.stage_ms_per_iteration) stages[s.name] = s.ms;
  t["stage_ms_per_iteration"] = stages;
  reports["train"] = t;
  info.json_extra = reports.dump();
  write_model_info(work, info);
  if (work != options.out) replace_model(work, options.out);
  return result;
}

}  // namespace splatpose::pipeline
