// SfM and localisation benchmark: numbers, never pass/fail.
//   bench_sfm [OBJ=out/madsim400] [SPARSE=OBJ-sparse] [--no-colmap] [--reuse] [--threads N]
// OBJ is made with `synth --preset madsim --size 400` when absent. Prints the SfM stage split
// (features, matching + verification, triangulation), the point count, and for every query of
// OBJ/test against ground_truth/query_poses.json: % localised by PnP, median rotation error,
// median camera-centre error as % of the camera distance, per-step in-process timings, and
// the same accuracy for the COLMAP path.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "engine/core/error.hpp"
#include "engine/dataset/madsim.hpp"
#include "engine/dataset/transforms.hpp"
#include "sfm/localizer.hpp"
#include "sfm/reference_model.hpp"
#include "assets/synth/synth.hpp"

namespace fs = std::filesystem;
using namespace splatpose;

static double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}
static double pct(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, size_t(q * double(v.size())))];
}

struct Accuracy {
  int n = 0, pnp = 0, fallback = 0, failed = 0;
  std::vector<double> rot, centre;  // over pnp results
};

static Accuracy score(const std::vector<sfm::Localization>& results, const std::vector<Pose>& truth) {
  Accuracy a;
  for (size_t i = 0; i < results.size(); ++i) {
    const sfm::Localization& l = results[i];
    ++a.n;
    if (l.status == "pnp") {
      ++a.pnp;
      a.rot.push_back(rotation_error_deg(l.cam_from_world, truth[i]));
      a.centre.push_back(centre_error_pct(l.cam_from_world, truth[i]));
    } else if (l.status == "fallback") {
      ++a.fallback;
    } else {
      ++a.failed;
    }
  }
  return a;
}

static void print_accuracy(const char* label, const Accuracy& a) {
  int within = 0;
  for (size_t i = 0; i < a.rot.size(); ++i) within += a.rot[i] <= 2.0 && a.centre[i] <= 2.0;
  std::printf("%-10s within 2 deg / 2 %%: %d/%d = %.1f %%\n", label, within, a.n, 100.0 * within / std::max(1, a.n));
  std::printf("%-10s localised %d/%d = %.1f %% (fallback %d, failed %d); rotation error median %.4f deg (p90 %.4f, max %.3f);"
              " centre error median %.4f %% of distance (p90 %.4f, max %.3f)\n",
              label, a.pnp, a.n, 100.0 * a.pnp / std::max(1, a.n), a.fallback, a.failed, median(a.rot), pct(a.rot, 0.9),
              a.rot.empty() ? 0 : *std::max_element(a.rot.begin(), a.rot.end()), median(a.centre), pct(a.centre, 0.9),
              a.centre.empty() ? 0 : *std::max_element(a.centre.begin(), a.centre.end()));
}

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // progress lines as they come, also into a file
  fs::path obj_dir = "out/madsim400", sparse;
  bool colmap_path = true, reuse = false;
  int threads = 2, max_queries = 1 << 30;
  std::vector<std::string> pos;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--no-colmap") colmap_path = false;
    else if (a == "--reuse") reuse = true;
    else if (a == "--threads" && i + 1 < argc) threads = std::stoi(argv[++i]);
    else if (a == "--queries" && i + 1 < argc) max_queries = std::stoi(argv[++i]);
    else pos.push_back(a);
  }
  if (pos.size() > 0) obj_dir = pos[0];
  sparse = pos.size() > 1 ? fs::path(pos[1]) : fs::path(obj_dir.string() + "-sparse");
  try {
    if (!fs::exists(obj_dir / "transforms.json")) {
      std::printf("generating %s (synth --preset madsim --size 400) ...\n", obj_dir.c_str());
      synth::SynthOptions o;
      o.out = obj_dir;
      o.preset = "madsim";
      o.size = 400;
      o.threads = threads;
      const synth::SynthSummary s = synth::generate_object(o);
      std::printf("synth: %.1f s for %d references and %d queries at %d px\n", s.seconds, s.references, s.queries, s.size);
    }
    MadSimObject object = open_madsim(obj_dir);
    if (int(object.queries.size()) > max_queries) {  // an even spread over the types
      std::vector<QueryImage> some;
      const double step = double(object.queries.size()) / max_queries;
      for (int i = 0; i < max_queries; ++i) some.push_back(object.queries[size_t(i * step)]);
      object.queries = some;
    }
    std::vector<int> refs(object.references.size());
    for (size_t i = 0; i < refs.size(); ++i) refs[i] = int(i);
    std::printf("object %s: %zu references, %zu queries, %dx%d\n", obj_dir.c_str(), refs.size(), object.queries.size(),
                object.intrinsics.width, object.intrinsics.height);

    if (!(reuse && fs::exists(sparse / "references.bin"))) {
      sfm::SfmOptions so;
      so.threads = threads;
      const sfm::SfmReport r = sfm::build_reference_model(object, refs, sparse, so);
      std::printf("SfM (%d threads): %.1f s total = features %.1f s + matching %.1f s (of which COLMAP verification %.1f s)"
                  " + triangulation %.1f s\n",
                  threads, r.total_ms / 1000, r.extract_ms / 1000, r.match_ms / 1000, r.verify_ms / 1000,
                  r.triangulate_ms / 1000);
      std::printf("SfM: %.0f keypoints/view, %zu pairs, %zu matches, %zu verified pairs, %zu verified matches,"
                  " %zu points, mean track %.2f, mean reprojection %.3f px\n",
                  r.mean_keypoints, r.pairs, r.matches, r.verified_pairs, r.verified_matches, r.points,
                  r.mean_track_length, r.mean_reprojection_px);
    } else {
      std::printf("SfM: reusing %s\n", sparse.c_str());
    }

    // Ground truth of every query, in object.queries order.
    const Transforms gt = read_transforms(obj_dir / "ground_truth" / "query_poses.json");
    std::map<std::string, Pose> truth_by_name;
    for (const TransformsFrame& f : gt.frames) truth_by_name[f.file_path] = f.pose();
    std::vector<Pose> truth;
    std::vector<fs::path> paths;
    for (const QueryImage& q : object.queries) {
      auto it = truth_by_name.find(q.name);
      if (it == truth_by_name.end()) throw Error(q.name + ": no true pose in query_poses.json");
      truth.push_back(it->second);
      paths.push_back(q.image_path);
    }

    const auto t_load = std::chrono::steady_clock::now();
    const sfm::Localizer localizer(sparse);
    std::printf("Localizer load: %.0f ms\n",
                std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_load).count());
    std::vector<sfm::Localization> in;
    std::vector<double> ms, fe, re, ma, pn, rf, inl, corr;
    int thorough = 0;
    for (const QueryImage& q : object.queries) {
      const Image rgb = load_rgb(object, q.image_path);
      in.push_back(localizer.localize(rgb));
      const sfm::Localization& l = in.back();
      ms.push_back(l.ms);
      fe.push_back(l.features_ms);
      re.push_back(l.retrieval_ms);
      ma.push_back(l.matching_ms);
      pn.push_back(l.pnp_ms);
      rf.push_back(l.refine_ms);
      inl.push_back(l.inliers);
      corr.push_back(l.correspondences);
      thorough += l.feature_passes > 1;
      const double off_deg = rotation_error_deg(l.cam_from_world, truth[in.size() - 1]);
      if (l.status != "pnp") std::printf("  in-process %s: %s (%s)\n", q.name.c_str(), l.status.c_str(), l.message.c_str());
      else if (off_deg > 2.0)
        std::printf("  in-process %s: %.2f deg off with %d inliers of %d matches\n", q.name.c_str(), off_deg, l.inliers,
                    l.correspondences);
    }
    print_accuracy("inprocess", score(in, truth));
    std::printf("inprocess: %d of %zu queries took the thorough second feature pass\n", thorough, in.size());
    std::printf("inprocess ms/query: median %.1f (p90 %.1f) = features %.1f + retrieval %.2f + matching %.1f + PnP %.1f"
                " + refinement %.2f (medians); %.0f correspondences, %.0f inliers (medians)\n",
                median(ms), pct(ms, 0.9), median(fe), median(re), median(ma), median(pn), median(rf), median(corr),
                median(inl));
    const auto below = [&](double n) { return std::count_if(inl.begin(), inl.end(), [n](double v) { return v < n; }); };
    std::printf("inprocess inliers: p5 %.0f, p10 %.0f; %td queries below 30, %td below 40 (photometric refinement's"
                " trigger in detect)\n",
                pct(inl, 0.05), pct(inl, 0.1), below(30), below(40));

    if (colmap_path) {
      const auto t0 = std::chrono::steady_clock::now();
      sfm::LocalizerOptions lo;
      lo.colmap_log = sparse.string() + "-localize.log";
      std::filesystem::remove(lo.colmap_log);
      const std::vector<sfm::Localization> cm = sfm::localize_with_colmap(sparse, paths, lo);
      const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      print_accuracy("colmap", score(cm, truth));
      std::printf("colmap: %.1f s for %zu queries (%.0f ms/query)\n", s, paths.size(), 1000 * s / paths.size());
      std::vector<double> diff_rot, diff_c;
      for (size_t i = 0; i < cm.size(); ++i)
        if (cm[i].status == "pnp" && in[i].status == "pnp") {
          diff_rot.push_back(rotation_error_deg(cm[i].cam_from_world, in[i].cam_from_world));
          diff_c.push_back(100.0 * (cm[i].cam_from_world.center() - in[i].cam_from_world.center()).norm() /
                           truth[i].center().norm());
        }
      std::printf("inprocess vs colmap (both pnp: %zu): rotation median %.4f deg, centre median %.4f %%\n",
                  diff_rot.size(), median(diff_rot), median(diff_c));
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_sfm: %s\n", e.what());
    return 1;
  }
  return 0;
}
