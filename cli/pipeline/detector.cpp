#include "cli/pipeline/detector.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <future>
#include <tuple>
#include <opencv2/imgproc.hpp>

#include "engine/core/stopwatch.hpp"
#include "engine/core/error.hpp"
#include "engine/core/sha256.hpp"
#include "engine/dataset/transforms.hpp"
#include "engine/render/renderer.hpp"
#include "scoring/scorer.hpp"
#include "engine/splat/ply.hpp"

namespace splatpose::pipeline {

namespace fs = std::filesystem;


struct Detector::Stages {
  Stages(const gpu::Context& ctx, const fs::path& model_dir, const ModelInfo& info, const DetectorOptions& options)
      : localizer(sparse_dir(model_dir), options.localizer), model(ctx), renderer(ctx),
        scorer(ctx, scoring::ScorerOptions{.weights = options.weights, .backbone = info.backbone, .map = info.map}) {}
  sfm::Localizer localizer;
  render::DeviceModel model;
  render::Renderer renderer;
  scoring::Scorer scorer;
  std::optional<ModelRefinement> refinement;  // absent with RefineMode::never
};

std::map<std::string, Pose> load_given_poses(const fs::path& transforms_json) {
  std::map<std::string, Pose> poses;
  for (const TransformsFrame& f : read_transforms(transforms_json).frames) poses[f.file_path] = f.pose();
  if (poses.empty()) fail_file(transforms_json, "has no frames");
  return poses;
}

// The given pose of `name`, or a failed localisation saying it has none.
static sfm::Localization given_pose(const std::map<std::string, Pose>& poses, const std::string& name) {
  sfm::Localization l;
  const auto it = poses.find(name);
  if (it == poses.end()) {
    l.status = "failed";
    l.message = "no given pose for " + name;
  } else {
    l.status = "given";
    l.cam_from_world = it->second;
  }
  return l;
}

Detector::Detector(const gpu::Context& ctx, const fs::path& model_dir, const DetectorOptions& options)
    : Detector(ctx, model_dir, read_model_info(model_dir), options) {}

Detector::Detector(const gpu::Context& ctx, const fs::path& model_dir, const ModelInfo& info, const DetectorOptions& options)
    : info_(info), options_(options), model_dir_(model_dir) {
  if (options.threshold)
    scale_ = ScoreScale{*options.threshold, default_score_span(*options.threshold)};
  else if (info_.threshold)
    scale_ = ScoreScale{*info_.threshold, info_.score_span};
  if (info_.map.colour_weight == 0.0f && !info_.map.subtract_p90)
    spdlog::warn("{}: the model predates the anomaly map's colour term; it is scored with the map it was "
                 "calibrated with (retrain it for the current scorer)",
                 model_json_path(model_dir).string());
  overlap_ = options.overlap_localisation.value_or(ctx.info().type != gpu::DeviceType::cpu);
  // The threshold holds only for the weights it was calibrated with: the file hashed here
  // is the file the scorer loads.
  weights_path_ = options.weights.empty() ? scoring::default_weights_path(info_.backbone) : options.weights;
  DetectorOptions stage_options = options;
  std::error_code ec;
  if (fs::is_regular_file(weights_path_, ec)) {  // else the scorer fails, naming where it looked
    weights_sha256_ = sha256_file_hex(weights_path_);
    if (info_.weights_sha256.empty()) {
      if (info_.threshold)
        spdlog::warn("{}: records no weights hash (written before model.json recorded one); scoring with {}",
                     model_json_path(model_dir).string(), weights_path_.string());
    } else if (info_.weights_sha256 != weights_sha256_) {
      fail_file(model_json_path(model_dir),
                "was calibrated with other " + info_.backbone + " weights (sha256 " + info_.weights_sha256.substr(0, 12) +
                    "...) than " + weights_path_.string() + " (sha256 " + weights_sha256_.substr(0, 12) +
                    "...): pass the weights it was trained with (--weights FILE), or retrain");
    }
    stage_options.weights = weights_path_;
  }
  stages_ = std::make_unique<Stages>(ctx, model_dir, info_, stage_options);
  const splat::GaussianModel gaussians = splat::read_ply(point_cloud_path(model_dir));
  stages_->model.upload(gaussians);
  if (options.refine != RefineMode::never) {
    stages_->refinement.emplace(ctx, gaussians, stages_->localizer.reference_poses(), info_.pose_loss_limit,
                                model_dir, options.store_view_bank);
  }
}

Detector::~Detector() = default;

// RGB over white at the file's size (localisation works at the SfM model's resolution),
// undistorted as the references were; a different aspect ratio cannot be the same camera.
static Image load_query(const fs::path& path, const Intrinsics& camera, const Distortion& distortion) {
  Image rgb = to_rgb_over(read_image(path));
  const double aspect = double(rgb.width) / rgb.height, model_aspect = double(camera.width) / camera.height;
  if (std::abs(aspect - model_aspect) > 0.01 * model_aspect)
    fail_file(path, "is " + std::to_string(rgb.width) + "x" + std::to_string(rgb.height) +
                        ", not the model's aspect ratio (" + std::to_string(camera.width) + "x" +
                        std::to_string(camera.height) + ")");
  return pinhole_image(rgb, camera, distortion);
}

static Image at_size(const Image& rgb, const Intrinsics& camera) {
  return rgb.width == camera.width && rgb.height == camera.height ? rgb : resize_image(rgb, camera.width, camera.height);
}

void Detector::render_and_score(Detection& d) {
  if (d.pose.status == "failed") {
    d.error = d.pose.message.empty() ? "localisation failed" : d.pose.message;
    return;
  }
  auto t0 = Clock::now();
  if (!options_.against.empty()) {
    // eval names queries test/<type>/<n>.png; the twin is DIR/<type>/<n>.png.
    fs::path rel(d.name);
    if (!rel.empty() && *rel.begin() == "test") rel = rel.lexically_relative("test");
    d.render = at_size(load_query(options_.against / rel, info_.camera, {}), info_.camera);
  } else {
    d.render = stages_->renderer.render(stages_->model, info_.camera, d.pose.cam_from_world).rgb;
    d.render_gpu = stages_->renderer.last_stats().stages;
  }
  d.render_ms = ms_since(t0);
  t0 = Clock::now();
  d.map = stages_->scorer.anomaly_map(d.query, d.render);
  d.score_ms = ms_since(t0);
  d.score_gpu = stages_->scorer.last_stage_times();
  d.scored = true;
}

std::optional<double> Detector::fit_loss(const Image& query, const Pose& pose) {
  if (!stages_->refinement) return std::nullopt;
  return stages_->refinement->refiner().fit_loss(stages_->renderer, stages_->model, info_.camera, query, pose);
}

Detection Detector::detect_one(const fs::path& image, const std::string& name) {
  return std::move(detect({image}, {name}).front());
}

std::vector<Detection> Detector::detect(const std::vector<fs::path>& images, const std::vector<std::string>& names) {
  std::vector<Detection> out(images.size());
  std::vector<std::size_t> readable;
  for (std::size_t i = 0; i < images.size(); ++i) {
    Detection& d = out[i];
    d.name = names.at(i);
    d.image_path = images[i];
    const auto t0 = Clock::now();
    try {
      d.query = load_query(images[i], info_.camera, info_.distortion);
      readable.push_back(i);
    } catch (const Error& e) {
      d.pose.status = "failed";
      d.pose.message = e.what();
      d.error = e.what();
    }
    d.total_ms = ms_since(t0);
  }
  const bool against = !options_.against.empty();
  const bool given = !options_.given_poses.empty() || against;
  if (!given && options_.localizer.method == "colmap") {
    if (info_.distortion.any())
      throw Error("--localizer colmap hands COLMAP the image files as they are, and this model's camera has lens "
                  "distortion: localise in process (the default)");
    std::vector<fs::path> paths;
    for (std::size_t i : readable) paths.push_back(images[i]);
    const auto t0 = Clock::now();
    std::vector<sfm::Localization> poses =
        paths.empty() ? std::vector<sfm::Localization>{} : sfm::localize_with_colmap(sparse_dir(model_dir_), paths, options_.localizer);
    const double share = readable.empty() ? 0 : ms_since(t0) / double(readable.size());
    for (std::size_t k = 0; k < readable.size(); ++k) {
      Detection& d = out[readable[k]];
      d.pose = poses.at(k);
      d.localize_ms = share;
    }
  }
  // In-process localisation (host) of the next query runs while the current one is
  // rendered and scored (device).
  const bool localize_here = !against && !given && options_.localizer.method != "colmap";
  const bool overlap = localize_here && overlap_ && readable.size() > 1;
  const auto localize = [this, &out](std::size_t i) {
    const auto t0 = Clock::now();
    sfm::Localization l = stages_->localizer.localize(out[i].query);
    return std::pair(std::move(l), ms_since(t0));
  };
  std::future<std::pair<sfm::Localization, double>> next;
  if (overlap) next = std::async(std::launch::async, localize, readable.front());
  std::size_t done = 0;
  for (std::size_t k = 0; k < readable.size(); ++k) {
    Detection& d = out[readable[k]];
    if (against) {
      d.pose.status = "given";
    } else if (given) {
      d.pose = given_pose(options_.given_poses, d.name);
    } else if (localize_here) {
      std::tie(d.pose, d.localize_ms) = overlap ? next.get() : localize(readable[k]);
      if (overlap && k + 1 < readable.size()) next = std::async(std::launch::async, localize, readable[k + 1]);
    }
    const double matched_ms = d.localize_ms;
    const auto t1 = Clock::now();
    d.query = at_size(d.query, info_.camera);  // refine, render and score at the 3DGS model's size
    if (!against && stages_->refinement && wants_refinement(d.pose, options_.refine)) {
      stages_->refinement->refine(d.pose, stages_->renderer, stages_->model, info_.camera, d.query);
      d.localize_ms += d.pose.photometric_ms;  // part of localisation, on the device
    }
    render_and_score(d);
    d.total_ms += matched_ms + ms_since(t1);
    spdlog::debug("{}: {} ({} inliers), score {:.4g}, {:.0f} ms", d.name, d.pose.status, d.pose.inliers,
                  d.scored ? d.map.score : NAN, d.total_ms);
    if (options_.on_progress) options_.on_progress(++done, readable.size());
  }
  return out;
}

// --- output images ---

static cv::Mat to_cv_rgb8(const Image& rgb) {
  cv::Mat m(rgb.height, rgb.width, CV_8UC3);
  for (int y = 0; y < rgb.height; ++y)
    for (int x = 0; x < rgb.width; ++x)
      for (int c = 0; c < 3; ++c)
        m.at<cv::Vec3b>(y, x)[c] = cv::saturate_cast<uchar>(std::lround(255.0f * std::clamp(rgb.at(x, y, c), 0.0f, 1.0f)));
  return m;
}

static Image from_cv_rgb8(const cv::Mat& m) {
  Image img(m.cols, m.rows, 3);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x)
      for (int c = 0; c < 3; ++c) img.at(x, y, c) = m.at<cv::Vec3b>(y, x)[c] / 255.0f;
  return img;
}

// The 224 map at the query's size, bilinear (align_corners = false, as the map's own upsampling).
static cv::Mat map_at(const scoring::AnomalyMap& map, int width, int height) {
  cv::Mat small(map.height, map.width, CV_32F, const_cast<float*>(map.values.data()));
  cv::Mat big;
  cv::resize(small, big, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
  return big;
}

std::vector<float> map_in_output_units(const scoring::AnomalyMap& map, const std::optional<ScoreScale>& scale) {
  std::vector<float> values = map.values;
  if (scale)
    for (float& v : values) v = float(scale->normalised(v));
  return values;
}

// Outlines of a 0/255 mask drawn onto an RGB image.
static void draw_outline(cv::Mat& rgb, const cv::Mat& mask, const cv::Scalar& colour) {
  std::vector<std::vector<cv::Point>> contours;
  cv::findContours(mask.clone(), contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
  cv::drawContours(rgb, contours, -1, colour, 1, cv::LINE_8);
}

static cv::Mat make_panel(const Detection& d, const cv::Mat& query, const cv::Mat& render, const cv::Mat& overlay,
                          const cv::Mat& pred_mask, const Image* truth, const std::optional<ScoreScale>& scale) {
  const int w = query.cols, h = query.rows;
  const auto [pw, ph] = panel_size(w, h);
  const int top = ph - h;
  cv::Mat panel(ph, pw, CV_8UC3, cv::Scalar(255, 255, 255));
  query.copyTo(panel(cv::Rect(0, top, w, h)));
  render.copyTo(panel(cv::Rect(w, top, w, h)));
  cv::Mat outlined = overlay.clone();
  if (truth) {
    cv::Mat t(truth->height, truth->width, CV_8U);
    for (int y = 0; y < truth->height; ++y)
      for (int x = 0; x < truth->width; ++x) t.at<uchar>(y, x) = truth->at(x, y, 0) > 0.0f ? 255 : 0;
    cv::Mat at_size;
    cv::resize(t, at_size, cv::Size(w, h), 0, 0, cv::INTER_NEAREST);
    draw_outline(outlined, at_size, cv::Scalar(255, 255, 255));
  }
  if (!pred_mask.empty()) draw_outline(outlined, pred_mask, cv::Scalar(255, 0, 0));
  outlined.copyTo(panel(cv::Rect(2 * w, top, w, h)));
  // Colour bar: the heat map's scale, top = 1, the threshold (0.5) ticked in black.
  const int bar_x = 3 * w + 12, bar_w = 16;
  cv::Mat ramp(h, 1, CV_8U);
  for (int y = 0; y < h; ++y) ramp.at<uchar>(y, 0) = cv::saturate_cast<uchar>(255.0 * (h - 1 - y) / std::max(1, h - 1));
  cv::Mat bar_bgr, bar_rgb;
  cv::applyColorMap(ramp, bar_bgr, cv::COLORMAP_JET);
  cv::cvtColor(bar_bgr, bar_rgb, cv::COLOR_BGR2RGB);
  cv::Mat bar;
  cv::resize(bar_rgb, bar, cv::Size(bar_w, h), 0, 0, cv::INTER_NEAREST);
  bar.copyTo(panel(cv::Rect(bar_x, top, bar_w, h)));
  if (scale) cv::line(panel, {bar_x - 4, top + h / 2}, {bar_x + bar_w + 3, top + h / 2}, cv::Scalar(0, 0, 0), 1);
  std::string title = d.name;
  cv::Scalar colour(0, 0, 0);
  if (scale) {
    const bool anomalous = scale->anomalous(d.map.score);
    title += fmt::format("  pred_score {:.3f}  {}", scale->pred_score(d.map.score), anomalous ? "ANOMALOUS" : "good");
    colour = anomalous ? cv::Scalar(200, 0, 0) : cv::Scalar(0, 130, 0);
  } else {
    title += fmt::format("  raw score {:.4g}", d.map.score);
  }
  cv::putText(panel, title, {4, top - 7}, cv::FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv::LINE_AA);
  return panel;
}

DetectionFiles write_detection_images(const fs::path& out_dir, const Detection& d, const std::optional<ScoreScale>& scale,
                                      const Image* truth) {
  DetectionFiles files;
  if (!d.render.empty()) {
    files.render = out_dir / "renders" / output_name(d.name, ".png");
    write_png(files.render, d.render);
  }
  if (!d.scored) return files;
  Image map(d.map.width, d.map.height, 1);
  map.pixels = map_in_output_units(d.map, scale);
  files.anomaly_map = out_dir / "maps" / output_name(d.name, ".exr");
  write_float_image(files.anomaly_map, map);

  const fs::path rel = output_name(d.name, ".png");
  const int w = d.query.width, h = d.query.height;
  const cv::Mat values = map_at(d.map, w, h);
  // The threshold at mid-scale so colours mean the same across images; without one the
  // image's own maximum is the top of the scale.
  cv::Mat grey;
  if (scale)
    values.convertTo(grey, CV_8U, 255.0 / scale->span, 255.0 * (0.5 - scale->threshold / scale->span));
  else
    values.convertTo(grey, CV_8U, 255.0 / std::max(1e-12, double(d.map.score)));
  cv::Mat bgr, rgb;
  cv::applyColorMap(grey, bgr, cv::COLORMAP_JET);
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  files.heatmap = out_dir / "heatmaps" / rel;
  write_png(files.heatmap, from_cv_rgb8(rgb));
  cv::Mat overlay;
  cv::addWeighted(to_cv_rgb8(d.query), 0.5, rgb, 0.5, 0.0, overlay);
  files.overlay = out_dir / "overlays" / rel;
  write_png(files.overlay, from_cv_rgb8(overlay));
  cv::Mat pred_mask;
  if (scale) {
    pred_mask = cv::Mat(h, w, CV_8U);
    Image mask(w, h, 1);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const bool on = scale->anomalous(values.at<float>(y, x));
        mask.at(x, y, 0) = on ? 1.0f : 0.0f;
        pred_mask.at<uchar>(y, x) = on ? 255 : 0;
      }
    files.mask = out_dir / "masks" / rel;
    write_png(files.mask, mask);
  }
  files.panel = out_dir / "panels" / rel;
  write_png(files.panel,
            from_cv_rgb8(make_panel(d, to_cv_rgb8(d.query), to_cv_rgb8(d.render), overlay, pred_mask, truth, scale)));
  return files;
}

}  // namespace splatpose::pipeline
