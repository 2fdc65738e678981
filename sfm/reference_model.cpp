#include "sfm/reference_model.hpp"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <exception>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "engine/core/stopwatch.hpp"
#include "engine/core/atomic_file.hpp"
#include "engine/core/json_text.hpp"
#include "engine/core/error.hpp"
#include "engine/core/progress.hpp"
#include "sfm/colmap.hpp"
#include "sfm/features.hpp"
#include "sfm/index.hpp"
#include "sfm/pairs.hpp"

namespace splatpose::sfm {

namespace fs = std::filesystem;


// Runs body(i) for i in [0, n) on `threads` workers; the first exception is rethrown. A
// set `stop` ends the loop at the next item with an Error.
static void parallel_for(int n, int threads, const std::atomic<bool>* stop, const std::function<void(int)>& body) {
  std::atomic<int> next{0};
  std::atomic<bool> failed{false};
  std::exception_ptr error;
  std::mutex mutex;
  auto work = [&] {
    while (!failed && !(stop && stop->load())) {
      const int i = next++;
      if (i >= n) return;
      try {
        body(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!error) error = std::current_exception();
        failed = true;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < std::max(1, threads); ++t) pool.emplace_back(work);
  work();
  for (std::thread& t : pool) t.join();
  if (error) std::rethrow_exception(error);
  if (stop && stop->load()) throw Error("SfM interrupted; nothing to resume from: run train again");
}

std::vector<std::pair<int, int>> similar_pairs(const std::vector<Pose>& poses, int k) {
  const int n = int(poses.size());
  std::set<std::pair<int, int>> pairs;
  for (int i = 0; i < n; ++i) {
    std::vector<std::pair<double, int>> order;
    const Eigen::Vector3d ai = poses[i].R.row(2).transpose(), ci = poses[i].center();
    for (int j = 0; j < n; ++j) {
      if (j == i) continue;
      const Eigen::Vector3d aj = poses[j].R.row(2).transpose(), cj = poses[j].center();
      const double angle = std::acos(std::clamp(ai.dot(aj), -1.0, 1.0));
      // Viewing-direction angle first; centre distance (relative to the distance to the
      // origin) breaks ties between rings of one rig.
      const double scale = std::max(1e-9, 0.5 * (ci.norm() + cj.norm()));
      order.emplace_back(angle + 1e-3 * (ci - cj).norm() / scale, j);
    }
    const int take = std::min<int>(k, int(order.size()));
    std::partial_sort(order.begin(), order.begin() + take, order.end());
    for (int m = 0; m < take; ++m) pairs.insert({std::min(i, order[m].second), std::max(i, order[m].second)});
  }
  return {pairs.begin(), pairs.end()};
}

// x2^T F x1 = 0 for continuous pixel coordinates, from two known world-to-camera poses.
static Eigen::Matrix3d fundamental(const Intrinsics& k, const Pose& p1, const Pose& p2) {
  const Eigen::Matrix3d R = p2.R * p1.R.transpose();
  const Eigen::Vector3d t = p2.t - R * p1.t;
  Eigen::Matrix3d tx;
  tx << 0, -t.z(), t.y(), t.z(), 0, -t.x(), -t.y(), t.x(), 0;
  Eigen::Matrix3d K;
  K << k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1;
  const Eigen::Matrix3d Kinv = K.inverse();
  return Kinv.transpose() * tx * R * Kinv;
}

static double line_distance(const Eigen::Vector3d& line, const Eigen::Vector2d& x) {
  const double n = std::hypot(line.x(), line.y());
  return n > 0 ? std::abs(line.x() * x.x() + line.y() * x.y() + line.z()) / n : 1e30;
}

using MatchList = std::vector<std::pair<std::uint32_t, std::uint32_t>>;
static MatchList match_known_pair(const DescriptorIndex& index1, const cv::Mat& float2, const Features& f1,
                                  const Features& f2, const Eigen::Matrix3d& F, float ratio, double epipolar_px) {
  // Query image 2's descriptors in image 1's index; keep one match per keypoint of image 1.
  const std::vector<DescriptorIndex::Match> raw = index1.match(float2, ratio);
  std::map<int, DescriptorIndex::Match> best;  // by keypoint of image 1
  for (const DescriptorIndex::Match& m : raw) {
    const Eigen::Vector3d x1(f1.xy[m.train].x(), f1.xy[m.train].y(), 1.0);
    const Eigen::Vector3d x2(f2.xy[m.query].x(), f2.xy[m.query].y(), 1.0);
    const double d2 = line_distance(F * x1, x2.head<2>());
    const double d1 = line_distance(F.transpose() * x2, x1.head<2>());
    if (std::max(d1, d2) > epipolar_px) continue;
    auto it = best.find(m.train);
    if (it == best.end() || m.distance2 < it->second.distance2) best[m.train] = m;
  }
  MatchList out;
  out.reserve(best.size());
  for (const auto& [train, m] : best) out.emplace_back(std::uint32_t(train), std::uint32_t(m.query));
  return out;
}

// Whether a point_triangulator log reports any triangulated point ("=> Triangulated N points").
static bool triangulated_any(const std::string& log) {
  const std::string key = "=> Triangulated ";
  for (std::size_t at = log.find(key); at != std::string::npos; at = log.find(key, at + 1))
    if (std::atoi(log.c_str() + at + key.size()) > 0) return true;
  return false;
}

fs::path colmap_log_path(const fs::path& sparse_dir) {
  fs::path log = sparse_dir;
  log += ".colmap.log";
  return log;
}

SfmReport build_reference_model(const MadSimObject& object, const std::vector<int>& reference_indices,
                                const fs::path& sparse_dir, const SfmOptions& options) {
  const auto t_start = Clock::now();
  const std::string colmap = resolve_colmap(options.colmap);  // fail before any work
  const int n = int(reference_indices.size());
  if (n < 2) throw Error(object.root.string() + ": SfM needs at least 2 reference views, got " + std::to_string(n));
  for (int idx : reference_indices)
    if (idx < 0 || size_t(idx) >= object.references.size())
      throw Error(object.root.string() + ": reference index " + std::to_string(idx) + " out of range (" +
                  std::to_string(object.references.size()) + " references)");
  const int threads = std::max(1, options.threads);
  const Intrinsics& K = object.intrinsics;

  // Everything is made in a sibling folder and renamed into place at the end.
  fs::path tmp = sparse_dir;
  tmp += ".tmp-" + std::to_string(::getpid());
  std::error_code ec;
  fs::remove_all(tmp, ec);
  fs::create_directories(tmp, ec);
  if (ec) fail_file(tmp, "cannot create directory: " + ec.message());
  struct Cleanup {
    fs::path dir;
    bool keep = false;
    ~Cleanup() {
      std::error_code e;
      if (!keep) fs::remove_all(dir, e);
    }
  } cleanup{tmp};
  const fs::path log = colmap_log_path(sparse_dir);
  fs::remove(log, ec);
  const fs::path db_path = tmp / "database.db";
  SfmReport report;
  report.references = size_t(n);

  // 1. Features (decode at load size, SIFT, global descriptor, keypoint colours).
  auto t0 = Clock::now();
  std::vector<Features> features(n);
  std::vector<std::vector<float>> globals(n);
  std::vector<Pose> poses(n);
  Progress extracting("sfm: features", std::size_t(n), "views");
  parallel_for(n, threads, options.stop, [&](int i) {
    const ReferenceView& v = object.references[reference_indices[i]];
    const Image rgb = load_rgb(object, v.image_path);
    features[i] = extract_features(rgb, options.max_features);
    globals[i] = global_descriptor(rgb);
    poses[i] = v.cam_from_world;
    extracting.step();
  });
  double kp_total = 0;
  for (const Features& f : features) kp_total += double(f.size());
  report.mean_keypoints = kp_total / n;
  report.extract_ms = ms_since(t0);

  // 2. Database with camera, images (ids 1..n in reference order), keypoints, descriptors.
  t0 = Clock::now();
  run_colmap(colmap, {"database_creator", "--database_path", db_path.string()}, log, options.colmap_timeout_s, options.stop);
  // Closed before triangulation: the model folder is renamed into place at the end, and
  // a connection still open then leaves the database's contents in its -wal file.
  std::optional<ColmapDatabase> database(std::in_place, db_path);
  ColmapDatabase& db = *database;
  db.begin();
  db.add_pinhole_camera(1, K);
  for (int i = 0; i < n; ++i) {
    const ReferenceView& v = object.references[reference_indices[i]];
    db.add_image(i + 1, colmap_image_name(i + 1, v.name), 1);
    db.add_features(i + 1, features[i].xy, features[i].scale, features[i].orientation, features[i].descriptors);
  }

  // 3. Pairs from the known poses; matching in-process (ratio test, known-pose epipolar check,
  //    one-to-one), then COLMAP's geometric verification of exactly these matches.
  const std::vector<std::pair<int, int>> pairs = similar_pairs(poses, options.pairs_per_view);
  report.pairs = pairs.size();
  std::vector<cv::Mat> floats(n);
  std::vector<std::unique_ptr<DescriptorIndex>> indices(n);
  parallel_for(n, threads, options.stop, [&](int i) {
    floats[i] = descriptors_as_float(features[i].descriptors);
    indices[i] = std::make_unique<DescriptorIndex>(floats[i]);
  });
  std::vector<std::vector<std::pair<std::uint32_t, std::uint32_t>>> matches(pairs.size());
  Progress matching("sfm: matching", pairs.size(), "pairs");
  parallel_for(int(pairs.size()), threads, options.stop, [&](int p) {
    const auto [i, j] = pairs[p];
    matches[p] = match_known_pair(*indices[i], floats[j], features[i], features[j], fundamental(K, poses[i], poses[j]),
                                  options.ratio, options.epipolar_px);
    matching.step();
  });
  std::string pair_list;
  for (size_t p = 0; p < pairs.size(); ++p) {
    const auto [i, j] = pairs[p];
    report.matches += matches[p].size();
    db.add_matches(i + 1, j + 1, matches[p]);
    pair_list += colmap_image_name(i + 1, object.references[reference_indices[i]].name) + " " +
                 colmap_image_name(j + 1, object.references[reference_indices[j]].name) + "\n";
  }
  db.commit();
  write_text_atomically(tmp / "pairs.txt", pair_list);
  const auto t_verify = Clock::now();
  spdlog::info("sfm: COLMAP verifies {} pairs", pairs.size());
  // Pairs whose matches are already in the database are only verified, not re-matched.
  run_colmap(colmap,
             {"matches_importer", "--database_path", db_path.string(), "--match_list_path", (tmp / "pairs.txt").string(),
              "--match_type", "pairs", "--SiftMatching.use_gpu", "0", "--SiftMatching.num_threads",
              std::to_string(threads)},
             log, options.colmap_timeout_s, options.stop);
  std::tie(report.verified_pairs, report.verified_matches) = db.verified_pairs();
  database.reset();
  report.verify_ms = ms_since(t_verify);
  report.match_ms = ms_since(t0);

  // 4. Triangulation with the known poses held fixed (and the camera: no intrinsics refinement).
  t0 = Clock::now();
  spdlog::info("sfm: {} of {} pairs verified ({:.0f} s); COLMAP triangulates", report.verified_pairs, report.pairs,
               report.verify_ms / 1000.0);
  std::vector<std::pair<int, std::string>> image_names;
  for (int i = 0; i < n; ++i)
    image_names.emplace_back(i + 1, colmap_image_name(i + 1, object.references[reference_indices[i]].name));
  write_known_pose_model(tmp / "input", K, image_names, poses);
  fs::create_directories(tmp / "triangulated", ec);
  fs::create_directories(tmp / "model", ec);
  const std::vector<std::string> triangulate = {
      "point_triangulator", "--database_path", db_path.string(), "--image_path", object.root.string(),
      "--input_path", (tmp / "input").string(), "--output_path", (tmp / "triangulated").string(),
      "--Mapper.extract_colors", "0", "--Mapper.ba_refine_focal_length", "0", "--Mapper.ba_refine_principal_point", "0",
      "--Mapper.ba_refine_extra_params", "0", "--Mapper.num_threads", std::to_string(threads)};
  fs::path triangulated = tmp / "triangulated";
  const std::uintmax_t log_size = fs::file_size(log, ec);
  const std::size_t log_before = ec ? 0 : std::size_t(log_size);  // where this command's output starts
  try {
    run_colmap(colmap, triangulate, log, options.colmap_timeout_s, options.stop);
  } catch (const Error& e) {
    if (options.stop && options.stop->load()) throw;
    // COLMAP 3.8 aborts (a CHECK on bundle_adjuster.Solve) when bundle adjustment gets no
    // points: none triangulated, or the few there were filtered out. With the poses known
    // that is a model without points; a caller that needs points (min_points) gets an error.
    const std::string run = read_text_file(log).substr(log_before);
    if (run.find("bundle_adjuster.Solve") == std::string::npos) throw;
    if (triangulated_any(run) && options.min_points > 0)
      throw Error(sparse_dir.string() + ": COLMAP's point_triangulator aborted in bundle adjustment with few points "
                  "(the views overlap too little, the part has little texture or the images are small): " + e.what());
    triangulated = tmp / "input";
  }
  run_colmap(colmap,
             {"model_converter", "--input_path", triangulated.string(), "--output_path",
              (tmp / "model").string(), "--output_type", "TXT"},
             log, options.colmap_timeout_s, options.stop);
  fs::remove_all(tmp / "triangulated", ec);
  fs::remove_all(tmp / "input", ec);

  std::vector<ModelPoint> points = read_model_points(tmp / "model" / "points3D.txt");
  const std::map<int, ModelImage> images = read_model_images(tmp / "model" / "images.txt");
  if (points.size() < options.min_points)
    // COLMAP ran fine (the log's tail is the converter's banner): what is missing is overlap.
    throw Error(sparse_dir.string() + ": SfM triangulated only " + std::to_string(points.size()) + " points from " +
                std::to_string(n) + " reference views (" + std::to_string(report.verified_pairs) + " of " +
                std::to_string(report.pairs) + " pairs verified; " + std::to_string(options.min_points) +
                " points needed): the views overlap too little; train on more of them");
  // Colours: the mean image colour over each point's observations.
  double err_sum = 0, obs = 0;
  for (ModelPoint& p : points) {
    Eigen::Vector3f c = Eigen::Vector3f::Zero();
    int m = 0;
    for (const auto& [img, idx] : p.track) {
      if (img < 1 || img > n || idx < 0 || size_t(idx) >= features[img - 1].size())
        fail_file(tmp / "model" / "points3D.txt", "observation outside the database's keypoints");
      c += features[img - 1].rgb[idx];
      ++m;
    }
    p.rgb = m > 0 ? Eigen::Vector3f(c / float(m)) : Eigen::Vector3f(0.5f, 0.5f, 0.5f);
    err_sum += p.error * double(p.track.size());
    obs += double(p.track.size());
  }
  write_model_points(tmp / "model" / "points3D.txt", points);
  report.points = points.size();
  report.mean_track_length = points.empty() ? 0 : obs / double(points.size());
  report.mean_reprojection_px = obs > 0 ? err_sum / obs : 0;

  // 5. Localisation index: per reference, its triangulated keypoints and their descriptors.
  ReferenceIndex index;
  index.intrinsics = K;
  index.max_features = options.max_features;
  std::map<std::int64_t, std::int32_t> compact;
  for (const ModelPoint& p : points) {
    compact[p.id] = std::int32_t(index.xyz.size());
    index.xyz.push_back(p.xyz);
    index.point_ids.push_back(p.id);
  }
  for (int i = 0; i < n; ++i) {
    IndexedReference r;
    r.name = object.references[reference_indices[i]].name;
    r.image_id = i + 1;
    r.cam_from_world = poses[i];
    r.global = globals[i];
    std::vector<int> rows;
    auto it = images.find(i + 1);
    if (it != images.end()) {
      const ModelImage& im = it->second;
      // COLMAP leaves images without any verified match without observations.
      if (!im.point_ids.empty() && im.point_ids.size() != features[i].size())
        fail_file(tmp / "model" / "images.txt", r.name + ": keypoint count differs from the database");
      for (size_t k = 0; k < im.point_ids.size(); ++k) {
        auto c = compact.find(im.point_ids[k]);
        if (im.point_ids[k] < 0 || c == compact.end()) continue;
        r.xy.push_back(features[i].xy[k]);
        r.keypoint.push_back(std::int32_t(k));
        r.point.push_back(c->second);
        rows.push_back(int(k));
      }
    }
    r.descriptors.create(int(rows.size()), 128, CV_8U);
    for (size_t m = 0; m < rows.size(); ++m) features[i].descriptors.row(rows[m]).copyTo(r.descriptors.row(int(m)));
    index.references.push_back(std::move(r));
  }
  write_index(tmp / kIndexFile, index);
  report.triangulate_ms = ms_since(t0);
  report.total_ms = ms_since(t_start);

  nlohmann::json j;
  j["object"] = object.root.string();
  j["references"] = report.references;
  j["image_size"] = {K.width, K.height};
  j["options"] = {{"pairs_per_view", options.pairs_per_view}, {"max_features", options.max_features},
                  {"ratio", options.ratio}, {"epipolar_px", options.epipolar_px}, {"threads", threads}};
  j["mean_keypoints"] = report.mean_keypoints;
  j["pairs"] = report.pairs;
  j["matches"] = report.matches;
  j["verified_pairs"] = report.verified_pairs;
  j["verified_matches"] = report.verified_matches;
  j["points"] = report.points;
  j["mean_reprojection_px"] = report.mean_reprojection_px;
  j["mean_track_length"] = report.mean_track_length;
  j["timing_ms"] = {{"extract", report.extract_ms}, {"match", report.match_ms}, {"verify", report.verify_ms},
                    {"triangulate", report.triangulate_ms}, {"total", report.total_ms}};
  write_text_atomically(tmp / "report.json", json_text(j));

  fs::rename(log, tmp / "colmap.log", ec);
  if (ec) fail_file(log, "cannot be moved into the model: " + ec.message());
  // Replace an earlier model only now that the new one is complete.
  if (fs::exists(sparse_dir, ec)) fs::remove_all(sparse_dir, ec);
  if (ec) fail_file(sparse_dir, "cannot replace the earlier model: " + ec.message());
  if (sparse_dir.has_parent_path()) fs::create_directories(sparse_dir.parent_path(), ec);
  fs::rename(tmp, sparse_dir, ec);
  if (ec) fail_file(sparse_dir, "cannot move the model into place: " + ec.message());
  cleanup.keep = true;
  return report;
}

SparsePoints read_sparse_points(const fs::path& sparse_dir) {
  std::error_code ec;
  const fs::path file = fs::is_directory(sparse_dir / "model", ec) ? sparse_dir / "model" / "points3D.txt"
                                                                   : sparse_dir / "points3D.txt";
  SparsePoints out;
  for (const ModelPoint& p : read_model_points(file)) {
    out.xyz.push_back(p.xyz.cast<float>());
    out.rgb.push_back(p.rgb);
  }
  return out;
}

}  // namespace splatpose::sfm
