#include "cli/pipeline/evaluate.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <numeric>
#include <sstream>

#include "engine/core/atomic_file.hpp"
#include "engine/core/json_text.hpp"
#include "engine/core/error.hpp"
#include "engine/core/progress.hpp"
#include "engine/dataset/madsim.hpp"
#include "scoring/metrics/metrics.hpp"
#include "scoring/metrics/report.hpp"

namespace splatpose::pipeline {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

bool is_single_object(const fs::path& data) { return poses_source(data).has_value(); }

// Ground truth at 224 px, nearest neighbour (PyTorch "nearest": src = floor(dst * in / out)), > 0.
static std::vector<std::uint8_t> mask_224_of(const Image& m) {
  std::vector<std::uint8_t> out(std::size_t(kMapSize) * kMapSize, 0);
  if (m.empty()) return out;
  for (int y = 0; y < kMapSize; ++y)
    for (int x = 0; x < kMapSize; ++x) {
      const int sx = std::min(m.width - 1, int(std::floor(double(x) * m.width / kMapSize)));
      const int sy = std::min(m.height - 1, int(std::floor(double(y) * m.height / kMapSize)));
      out[std::size_t(y) * kMapSize + x] = m.at(sx, sy, 0) > 0.0f ? 1 : 0;
    }
  return out;
}

std::vector<std::uint8_t> mask_224(const MadSimObject& object, const QueryImage& q) {
  return mask_224_of(read_mask(object, q));
}

namespace {

double mean_of(const std::vector<double>& v) {
  return v.empty() ? 0.0 : std::accumulate(v.begin(), v.end(), 0.0) / double(v.size());
}

struct Scored {
  std::string name, type;
  int label = 0;
  double pred = 0;  // pred_score (the raw score where there is no threshold)
  double raw = 0;   // the map's maximum
  std::size_t slot = 0;  // index into the map set
  DetectionFiles files;
};

// A metric that needs both classes is undefined on a set with one (a test folder of good
// images only, a defect type whose masks are empty): NaN here, null in metrics.json, "n/a"
// in the report, and eval still writes every score and map.
constexpr double kUndefined = std::numeric_limits<double>::quiet_NaN();

bool has_both(const std::vector<int>& labels) {
  return std::find(labels.begin(), labels.end(), 0) != labels.end() &&
         std::find(labels.begin(), labels.end(), 1) != labels.end();
}

bool has_both_pixel_classes(const metrics::MapSet& set) {
  bool normal = false, defect = false;
  for (const auto& mask : set.masks)
    for (std::uint8_t m : mask) (m ? defect : normal) = true;
  return normal && defect;
}

struct SubsetMetrics {
  double image_auroc = kUndefined, pixel_auroc = kUndefined, aupro = kUndefined;
  metrics::Curve pro;  // empty where AUPRO is undefined
};

// Image AUROC, pixel AUROC and AUPRO over the images `pick` selects.
SubsetMetrics metrics_of(const std::vector<Scored>& all, const metrics::MapSet& set,
                                 const std::function<bool(const Scored&)>& pick) {
  std::vector<double> scores;
  std::vector<int> labels;
  metrics::MapSet sub;
  sub.width = set.width;
  sub.height = set.height;
  for (const Scored& s : all) {
    if (!pick(s)) continue;
    scores.push_back(s.raw);  // not pred_score: its clamping would tie the extremes
    labels.push_back(s.label);
    sub.maps.push_back(set.maps[s.slot]);
    sub.masks.push_back(set.masks[s.slot]);
  }
  SubsetMetrics m;
  if (has_both(labels)) m.image_auroc = metrics::roc_auc(scores, labels);
  if (has_both_pixel_classes(sub)) {
    metrics::PixelMetrics px = metrics::pixel_metrics(sub);
    m.pixel_auroc = px.pixel_auroc;
    m.aupro = px.aupro;
    m.pro = std::move(px.pro);
  }
  return m;
}

// How close the poses came to the true ones of OBJ/ground_truth/query_poses.json (synth
// writes it): the share within 2 deg and 2 % of the camera's distance from the origin
// (a query without a pose, or without a true one, counts as a miss), and the medians.
json pose_accuracy(const std::vector<Detection>& detections, const std::map<std::string, Pose>& truth) {
  std::vector<double> rot, centre;
  int within = 0;
  for (const Detection& d : detections) {
    const auto it = truth.find(d.name);
    if (it == truth.end() || d.pose.status == "failed") continue;
    const double r = rotation_error_deg(d.pose.cam_from_world, it->second);
    const double c = centre_error_pct(d.pose.cam_from_world, it->second);
    rot.push_back(r);
    centre.push_back(c);
    within += r <= 2 && c <= 2;
  }
  auto median = [](std::vector<double> v) {
    if (v.empty()) return json(nullptr);
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return json(v[v.size() / 2]);
  };
  return {{"queries", detections.size()},
          {"within_2deg_2pct", detections.empty() ? 0.0 : double(within) / double(detections.size())},
          {"median_rotation_deg", median(rot)},
          {"median_centre_pct", median(centre)}};
}

}  // namespace

EvalSummary evaluate_object(const gpu::Context& ctx, const EvalOptions& options) {
  DetectorOptions detector_options = options.detector;
  std::unique_ptr<Progress> progress;  // made at the first query: the total counts the readable ones
  detector_options.on_progress = [&progress](std::size_t, std::size_t total) {
    if (!progress) progress = std::make_unique<Progress>("eval:", total, "queries");
    progress->step();
  };
  Detector detector(ctx, options.model, detector_options);
  const ModelInfo& info = detector.model();
  const std::optional<ScoreScale> scale = detector.scale();
  LoadOptions load;
  load.size = std::max(info.camera.width, info.camera.height);
  const MadSimObject object = open_madsim(options.data, load);
  if (object.queries.empty()) fail_file(options.data / "test", "has no query images");

  std::vector<QueryImage> queries;
  std::map<std::string, int> per_type_count;
  for (const QueryImage& q : object.queries) {
    const int seen = per_type_count[q.type]++;
    if (!options.limit_per_type || seen < *options.limit_per_type) queries.push_back(q);
  }
  spdlog::info("eval: {} queries of {}", queries.size(), object.object_name);

  std::vector<fs::path> paths;
  std::vector<std::string> names;
  for (const QueryImage& q : queries) {
    paths.push_back(q.image_path);
    names.push_back(q.name);
  }
  std::vector<Detection> detections = detector.detect(paths, names);

  metrics::MapSet set;
  set.width = set.height = kMapSize;
  std::vector<Scored> scored;
  std::map<std::string, int> status_count{{"pnp", 0}, {"refined", 0}, {"fallback", 0}, {"failed", 0}};
  std::vector<double> t_loc, t_render, t_score, t_total;
  for (std::size_t i = 0; i < detections.size(); ++i) {
    Detection& d = detections[i];
    status_count[d.pose.status]++;
    if (!d.scored) {
      spdlog::warn("{}: not scored ({}), left out of the metrics", d.name, d.error);
      continue;
    }
    if (d.map.width != kMapSize || d.map.height != kMapSize) throw Error("scorer returned a map that is not 224x224");
    t_loc.push_back(d.localize_ms);
    t_render.push_back(d.render_ms);
    t_score.push_back(d.score_ms);
    t_total.push_back(d.total_ms);
    Scored s{d.name, queries[i].type, queries[i].type == "good" ? 0 : 1, scale ? scale->pred_score(d.map.score) : d.map.score,
             d.map.score, set.maps.size(), {}};
    const Image truth = read_mask(object, queries[i]);
    s.files = write_detection_images(options.out, d, scale, truth.empty() ? nullptr : &truth);
    // The metrics see the maps eval writes (maps/<name>.exr): pred_score units, one affine
    // function of the raw map for every image, so pixel AUROC and AUPRO are the raw map's.
    set.maps.push_back(map_in_output_units(d.map, scale));
    set.masks.push_back(mask_224_of(truth));
    scored.push_back(s);
    // The full-size images are written; keep only the map in memory.
    d.query = Image();
    d.render = Image();
  }
  if (scored.empty()) throw Error("eval: no query could be scored");


  EvalSummary summary;
  summary.object = object.object_name;
  summary.num_images = int(scored.size());
  std::vector<double> all_scores;
  std::vector<int> all_labels;
  for (const Scored& s : scored) {
    all_scores.push_back(s.raw);
    all_labels.push_back(s.label);
  }
  const auto overall = metrics_of(scored, set, [](const Scored&) { return true; });
  summary.image_auroc = overall.image_auroc;
  summary.pixel_auroc = overall.pixel_auroc;
  summary.aupro = overall.aupro;
  if (std::isnan(summary.image_auroc))
    spdlog::warn("eval: every scored query is {}: image AUROC is undefined (null in metrics.json)",
                 all_labels.front() ? "defective" : "good");
  if (std::isnan(summary.pixel_auroc))
    spdlog::warn("eval: the ground truth has no defect pixels or no normal ones: pixel AUROC and AUPRO are "
                 "undefined (null in metrics.json)");

  std::map<std::string, std::array<double, 3>> per_type;
  for (const auto& [type, n] : per_type_count) {
    if (type == "good") continue;
    const std::string t = type;
    const SubsetMetrics m = metrics_of(scored, set, [&](const Scored& s) { return s.type == "good" || s.type == t; });
    per_type[t] = {m.image_auroc, m.pixel_auroc, m.aupro};
  }

  // pred_score and pred_label are detect's for the same image; without a threshold both
  // columns are empty.
  std::ostringstream csv;
  csv << "name,type,pred_score,raw_score,pred_label\n";
  csv.precision(9);
  for (const Scored& s : scored) {
    csv << s.name << "," << s.type << ",";
    if (scale) csv << s.pred;
    csv << "," << s.raw << ",";
    if (scale) csv << (scale->anomalous(s.raw) ? "true" : "false");
    csv << "\n";
  }
  write_text_atomically(options.out / "scores.csv", csv.str());

  json j;
  j["object"] = object.object_name;
  j["image_auroc"] = summary.image_auroc;
  j["pixel_auroc"] = summary.pixel_auroc;
  j["aupro"] = summary.aupro;
  j["num_images"] = summary.num_images;
  json pt = json::object();
  for (const auto& [type, m] : per_type) pt[type] = {{"image_auroc", m[0]}, {"pixel_auroc", m[1]}, {"aupro", m[2]}};
  j["per_type"] = pt;
  j["timing_ms"] = {{"localize", mean_of(t_loc)}, {"render", mean_of(t_render)}, {"score", mean_of(t_score)},
                    {"total", mean_of(t_total)}};
  j["localization"] = {{"pnp", status_count["pnp"]},
                       {"refined", status_count["refined"]},
                       {"fallback", status_count["fallback"]},
                       {"failed", status_count["failed"]}};
  if (status_count["given"] > 0) j["localization"]["given"] = status_count["given"];
  const fs::path truth_poses = options.data / "ground_truth" / "query_poses.json";
  if (status_count["given"] == 0 && fs::is_regular_file(truth_poses)) {
    const json accuracy = pose_accuracy(detections, load_given_poses(truth_poses));
    j["localization"]["accuracy"] = accuracy;
    spdlog::info("eval: {:.0f} % of the queries localised within 2 deg / 2 % of their true poses ({})",
                 100 * accuracy["within_2deg_2pct"].get<double>(), truth_poses.string());
  }
  j["not_scored"] = int(detections.size()) - summary.num_images;
  j["threshold"] = scale ? json(scale->threshold) : json(nullptr);
  if (scale) {
    j["score_normalization"] = {{"threshold", scale->threshold},
                                {"span", scale->span},
                                {"pred_score", "clamp(0.5 + (raw_score - threshold) / span, 0, 1)"},
                                {"maps", "0.5 + (raw - threshold) / span, unclamped"}};
    // The shipped threshold's image-level verdicts (the AUROCs above need none).
    const metrics::Confusion c = metrics::confusion_at(all_scores, all_labels, scale->threshold);
    j["at_threshold"] = {{"tp", c.tp},
                         {"fp", c.fp},
                         {"tn", c.tn},
                         {"fn", c.fn},
                         {"precision", c.precision()},
                         {"recall", c.recall()},
                         {"f1", c.f1()}};
  } else {
    j["score_normalization"] = nullptr;  // no threshold: scores.csv and maps/ hold raw values
  }
  summary.metrics_json = options.out / "metrics.json";
  write_text_atomically(summary.metrics_json, json_text(j));

  metrics::ReportData report;
  report.object = object.object_name;
  report.image_auroc = summary.image_auroc;
  report.pixel_auroc = summary.pixel_auroc;
  report.aupro = summary.aupro;
  if (!std::isnan(summary.image_auroc)) report.roc = metrics::roc_curve(all_scores, all_labels);
  report.pro = overall.pro;
  report.per_type = per_type;
  // The report shows pred_score, where the threshold is 0.5.
  report.threshold = scale ? 0.5 : NAN;
  report.worst_count = options.report_examples;
  for (const ReferenceView& v : object.references) {
    const Eigen::Vector3d c = v.cam_from_world.center();
    report.cameras.push_back({{c.x(), c.y(), c.z()}, "reference"});
  }
  for (const Detection& d : detections)
    if (d.pose.status != "failed" && options.detector.against.empty()) {  // --against scores at no pose
      const Eigen::Vector3d c = d.pose.cam_from_world.center();
      report.cameras.push_back({{c.x(), c.y(), c.z()}, d.pose.status});
    }
  // The report picks its worst cases itself; every image it may show lies beside it.
  auto rel = [&](const fs::path& p) { return p.empty() ? p : fs::relative(p, options.out); };
  for (const Scored& s : scored) {
    const fs::path query = options.out / "queries" / s.name;
    std::error_code ec;
    fs::create_directories(query.parent_path(), ec);
    fs::copy_file(object.root / s.name, query, fs::copy_options::overwrite_existing, ec);
    if (ec) fail_file(query, "cannot be written (" + ec.message() + ")");
    report.images.push_back({s.name, s.type, s.pred, s.raw, s.label, rel(query), rel(s.files.render), rel(s.files.heatmap),
                             rel(s.files.overlay), rel(s.files.panel)});
  }
  summary.report_html = options.out / "report.html";
  metrics::write_report_html(summary.report_html, report);
  return summary;
}

std::vector<EvalSummary> evaluate_objects(const gpu::Context& ctx, const EvalOptions& options) {
  std::vector<fs::path> objects;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(options.data, ec))
    if (entry.is_directory() && is_single_object(entry.path())) objects.push_back(entry.path());
  if (ec) fail_file(options.data, "cannot be listed (" + ec.message() + ")");
  std::sort(objects.begin(), objects.end());
  if (objects.empty()) fail_file(options.data, "is neither an object (no transforms.json) nor a folder of objects");

  std::vector<EvalSummary> all;
  for (const fs::path& obj : objects) {
    EvalOptions o = options;
    o.data = obj;
    o.model = options.model / obj.filename();
    o.out = options.out / obj.filename();
    all.push_back(evaluate_object(ctx, o));
  }
  // The mean of each metric is over the objects where it is defined.
  struct Mean {
    double sum = 0;
    int n = 0;
    void add(double v) {
      if (!std::isnan(v)) sum += v, ++n;
    }
    double value() const { return n ? sum / n : kUndefined; }
  } mi, mp, ma;
  const auto cell = [](double v) {
    std::ostringstream c;
    c.setf(std::ios::fixed);
    c.precision(3);
    if (std::isnan(v)) c << "n/a"; else c << v;
    return c.str();
  };
  json j;
  json per = json::object();
  std::ostringstream md;
  md << "| object | image AUROC | pixel AUROC | AUPRO | images |\n|---|---|---|---|---|\n";
  for (const EvalSummary& s : all) {
    per[s.object] = {{"image_auroc", s.image_auroc}, {"pixel_auroc", s.pixel_auroc}, {"aupro", s.aupro}, {"num_images", s.num_images}};
    mi.add(s.image_auroc);
    mp.add(s.pixel_auroc);
    ma.add(s.aupro);
    md << "| " << s.object << " | " << cell(s.image_auroc) << " | " << cell(s.pixel_auroc) << " | " << cell(s.aupro)
       << " | " << s.num_images << " |\n";
  }
  j["objects"] = per;
  j["mean"] = {{"image_auroc", mi.value()}, {"pixel_auroc", mp.value()}, {"aupro", ma.value()}};
  md << "| **mean** | " << cell(mi.value()) << " | " << cell(mp.value()) << " | " << cell(ma.value()) << " | |\n";
  write_text_atomically(options.out / "metrics.json", json_text(j));
  write_text_atomically(options.out / "table.md", md.str());
  return all;
}

}  // namespace splatpose::pipeline
