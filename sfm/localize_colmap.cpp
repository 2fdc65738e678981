// The batch localisation path: COLMAP registers the queries against the reference model.
#include "sfm/localizer.hpp"

#include <unistd.h>

#include <opencv2/calib3d.hpp>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <cerrno>
#include <atomic>
#include <chrono>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "engine/core/stopwatch.hpp"
#include "engine/core/atomic_file.hpp"
#include "engine/core/json_text.hpp"
#include "engine/core/error.hpp"
#include "sfm/colmap.hpp"
#include "sfm/features.hpp"
#include "sfm/index.hpp"
#include "sfm/query.hpp"

namespace splatpose::sfm {

namespace fs = std::filesystem;

std::vector<Localization> localize_with_colmap(const fs::path& sparse_dir, const std::vector<fs::path>& images,
                                               const LocalizerOptions& options) {
  const auto t_start = Clock::now();
  const std::string colmap = resolve_colmap(options.colmap);
  const ReferenceIndex index = read_index(sparse_dir / kIndexFile);
  const Intrinsics& K = index.intrinsics;
  for (const char* f : {"database.db", "model/cameras.txt", "model/images.txt", "model/points3D.txt"})
    if (!fs::is_regular_file(sparse_dir / f)) fail_file(sparse_dir / f, "missing (not a splatpose sparse model?)");

  // Work in a private copy of the database; the model directory stays read-only. mkdtemp:
  // a fresh folder only this process can know of (no guessable name, never one reused).
  std::error_code ec;
  std::string pattern = (fs::temp_directory_path(ec) / "splatpose-localize-XXXXXX").string();
  if (!::mkdtemp(pattern.data()))
    fail_file(pattern, std::string("cannot create a work directory: ") + std::strerror(errno));
  const fs::path work = pattern;
  fs::create_directories(work / "registered", ec);
  if (ec) fail_file(work, "cannot create a work directory: " + ec.message());
  struct Cleanup {
    fs::path dir;
    ~Cleanup() {
      std::error_code e;
      fs::remove_all(dir, e);
    }
  } cleanup{work};
  fs::copy_file(sparse_dir / "database.db", work / "database.db", ec);
  if (ec) fail_file(sparse_dir / "database.db", "cannot copy: " + ec.message());
  const fs::path log = options.colmap_log.empty() ? work / "colmap.log" : options.colmap_log;

  int max_id = 0;
  for (const IndexedReference& r : index.references) max_id = std::max(max_id, r.image_id);
  std::vector<Localization> results(images.size());
  std::vector<int> query_id(images.size(), -1), top1(images.size(), -1);
  std::vector<DescriptorIndex> matchers;
  matchers.reserve(index.references.size());
  for (const IndexedReference& r : index.references) matchers.emplace_back(descriptors_as_float(r.descriptors));

  ColmapDatabase db(work / "database.db");
  // Pairs by the database's names (colmap_image_name()), not the index's file names.
  const std::map<int, std::string> db_names = db.image_names();
  db.begin();
  std::string pair_list;
  for (size_t q = 0; q < images.size(); ++q) {
    Localization& out = results[q];
    Prepared p;
    try {
      p = prepare(read_image(images[q]), K);
    } catch (const Error& e) {
      p.message = e.what();
    }
    if (!p.ok) {
      out.status = "failed";
      out.message = p.message;
      continue;
    }
    const Features f = extract_features(p.rgb, index.max_features);
    const std::vector<float> global = global_descriptor(p.rgb);
    if (is_uniform(global)) {
      out.status = "failed";
      out.message = "blank image: no features to localise";
      continue;
    }
    // The in-process path's retrieval; matching is per retrieved reference here (COLMAP
    // takes matches per image pair), with a plain ratio test.
    const std::vector<int> retrieved = retrieve_references(index, global, options.retrieval_top_k);
    top1[q] = retrieved[0];
    out.top_reference = index.references[top1[q]].name;
    for (int r : retrieved) out.retrieved.push_back(index.references[r].cam_from_world);
    query_id[q] = max_id + 1 + int(q);
    const std::string name = "query/" + std::to_string(q) + ".png";
    db.add_image(query_id[q], name, 1);
    db.add_features(query_id[q], f.xy, f.scale, f.orientation, f.descriptors);
    const cv::Mat qf = descriptors_as_float(f.descriptors);
    for (int r : retrieved) {
      const IndexedReference& ref = index.references[r];
      std::map<int, DescriptorIndex::Match> best;
      for (const DescriptorIndex::Match& m : matchers[r].match(qf, options.ratio)) {
        auto it = best.find(m.train);
        if (it == best.end() || m.distance2 < it->second.distance2) best[m.train] = m;
      }
      // (reference keypoint, query keypoint): add_matches takes the first id's keypoint first.
      std::vector<std::pair<std::uint32_t, std::uint32_t>> matches;
      for (const auto& [row, m] : best) matches.emplace_back(std::uint32_t(ref.keypoint[row]), std::uint32_t(m.query));
      out.correspondences += int(matches.size());
      if (matches.empty()) continue;
      db.add_matches(ref.image_id, query_id[q], matches);
      const auto known = db_names.find(ref.image_id);
      if (known == db_names.end()) fail_file(sparse_dir / "database.db", "has no image " + std::to_string(ref.image_id));
      pair_list += known->second + " " + name + "\n";
    }
  }
  db.commit();

  bool any = !pair_list.empty();
  if (any) {
    write_text_atomically(work / "pairs.txt", pair_list);
    const std::string threads = "2";
    run_colmap(colmap,
               {"matches_importer", "--database_path", (work / "database.db").string(), "--match_list_path",
                (work / "pairs.txt").string(), "--match_type", "pairs", "--SiftMatching.use_gpu", "0",
                "--SiftMatching.num_threads", threads},
               log, options.colmap_timeout_s);
    std::ostringstream px;
    px << options.ransac_px;
    run_colmap(colmap,
               {"image_registrator", "--database_path", (work / "database.db").string(), "--input_path",
                (sparse_dir / "model").string(), "--output_path", (work / "registered").string(),
                "--Mapper.abs_pose_max_error", px.str(), "--Mapper.abs_pose_min_num_inliers",
                std::to_string(options.min_inliers), "--Mapper.ba_refine_focal_length", "0",
                "--Mapper.ba_refine_principal_point", "0", "--Mapper.ba_refine_extra_params", "0",
                "--Mapper.num_threads", threads},
               log, options.colmap_timeout_s);
    fs::create_directories(work / "registered_txt", ec);
    run_colmap(colmap,
               {"model_converter", "--input_path", (work / "registered").string(), "--output_path",
                (work / "registered_txt").string(), "--output_type", "TXT"},
               log, options.colmap_timeout_s);
  }
  const std::map<int, ModelImage> registered =
      any ? read_model_images(work / "registered_txt" / "images.txt") : std::map<int, ModelImage>{};
  const double per_image_ms = ms_since(t_start) / std::max<size_t>(1, images.size());
  for (size_t q = 0; q < images.size(); ++q) {
    Localization& out = results[q];
    out.ms = per_image_ms;
    if (out.status == "failed") continue;
    auto it = registered.find(query_id[q]);
    if (it != registered.end()) {
      out.status = "pnp";
      out.cam_from_world = it->second.cam_from_world;
      out.inliers = int(std::count_if(it->second.point_ids.begin(), it->second.point_ids.end(),
                                      [](std::int64_t id) { return id >= 0; }));
    } else {
      const IndexedReference& ref = index.references[top1[q]];
      out.status = "fallback";
      out.cam_from_world = ref.cam_from_world;
      out.message = "COLMAP did not register the image; pose of the top-1 reference " + ref.name;
    }
  }
  return results;
}

}  // namespace splatpose::sfm
