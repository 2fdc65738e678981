#include "sfm/localizer.hpp"

#include <unistd.h>

#include <opencv2/calib3d.hpp>

#include <algorithm>
#include <cstdlib>
#include <cstring>
#include <cerrno>
#include <atomic>
#include <chrono>
#include <future>
#include <optional>
#include <map>
#include <set>
#include <sstream>

#include "engine/core/stopwatch.hpp"
#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "sfm/colmap.hpp"
#include "sfm/features.hpp"
#include "sfm/index.hpp"
#include "sfm/query.hpp"

namespace splatpose::sfm {

namespace fs = std::filesystem;


namespace {


// Indices of the correspondences that project within `px` of their keypoint, in front of the camera.
std::vector<int> count_inliers(const std::vector<cv::Point3d>& obj, const std::vector<cv::Point2d>& img, const Pose& pose,
                               const Intrinsics& K, double px) {
  std::vector<int> out;
  const double thr2 = px * px;
  for (size_t i = 0; i < obj.size(); ++i) {
    const Eigen::Vector3d x = pose.R * Eigen::Vector3d(obj[i].x, obj[i].y, obj[i].z) + pose.t;
    if (x.z() <= 0) continue;
    const double du = K.fx * x.x() / x.z() + K.cx - img[i].x, dv = K.fy * x.y() / x.z() + K.cy - img[i].y;
    if (du * du + dv * dv <= thr2) out.push_back(int(i));
  }
  return out;
}

Pose to_pose(const cv::Mat& rvec, const cv::Mat& tvec) {
  cv::Matx33d R;
  cv::Rodrigues(rvec, R);
  Pose pose;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) pose.R(i, j) = R(i, j);
    pose.t[i] = tvec.at<double>(i);
  }
  return pose;
}

// LM on the RANSAC inliers, then again on the inliers at 4 px and 2 px (while enough remain).
Pose refine(const std::vector<cv::Point3d>& obj, const std::vector<cv::Point2d>& img, std::vector<int> inliers,
            const cv::Matx33d& Km, cv::Mat rvec, cv::Mat tvec, double ransac_px, int min_inliers) {
  const Intrinsics K{0, 0, Km(0, 0), Km(1, 1), Km(0, 2), Km(1, 2)};
  for (double px : {ransac_px, std::min(ransac_px, 4.0), std::min(ransac_px, 2.0)}) {
    if (px < ransac_px) {
      std::vector<int> tighter = count_inliers(obj, img, to_pose(rvec, tvec), K, px);
      if (int(tighter.size()) < std::max(6, min_inliers)) break;
      inliers = std::move(tighter);
    }
    std::vector<cv::Point3d> o;
    std::vector<cv::Point2d> p;
    for (int i : inliers) {
      o.push_back(obj[i]);
      p.push_back(img[i]);
    }
    cv::solvePnPRefineLM(o, p, Km, cv::noArray(), rvec, tvec);
  }
  return to_pose(rvec, tvec);
}

}  // namespace


struct Localizer::Impl {
  LocalizerOptions options;
  fs::path sparse_dir;
  ReferenceIndex index;

  std::vector<int> retrieve(const std::vector<float>& global) const {
    return retrieve_references(index, global, options.retrieval_top_k);
  }

  // The retrieved references' triangulated keypoints in one descriptor index (one search per
  // query keypoint instead of one per reference: ~k times cheaper), with each row's 3D point.
  // Two randomised KD-trees: with one, the approximate search misses the second-nearest point
  // often enough to let ambiguous matches of a symmetric part through the ratio test (one
  // benchmark query localised 28 deg off with 237 consistent "inliers").
  struct Candidates {
    std::vector<int> point;
    std::optional<DescriptorIndex> index;
  };
  Candidates candidates(const std::vector<int>& top) const {
    int total = 0;
    for (int r : top) total += floats[r].rows;
    Candidates c;
    if (total < 2) return c;
    cv::Mat data(total, 128, CV_32F);
    c.point.resize(total);
    int row = 0;
    for (int r : top) {
      if (floats[r].rows == 0) continue;  // a reference without triangulated keypoints
      floats[r].copyTo(data.rowRange(row, row + floats[r].rows));
      for (int i = 0; i < floats[r].rows; ++i) c.point[row + i] = index.references[r].point[i];
      row += floats[r].rows;
    }
    c.index.emplace(data, 2);
    return c;
  }

  // 2D-3D matches (query keypoint, point index). The ratio test compares the nearest descriptor
  // with the nearest one of a *different* 3D point, since a point seen in several references
  // has several close twins.
  std::vector<std::pair<int, int>> match(const Candidates& c, const cv::Mat& query_float) const {
    std::vector<std::pair<int, int>> out;
    if (!c.index || query_float.rows == 0) return out;
    cv::Mat nn, d2;
    constexpr int kNeighbours = 8;
    c.index->knn(query_float, kNeighbours, nn, d2, 48);
    const float r2 = options.ratio * options.ratio;
    std::map<int, std::pair<float, int>> best;  // point -> (distance, query): one query keypoint per point
    for (int q = 0; q < nn.rows; ++q) {
      const int first = nn.at<int>(q, 0);
      if (first < 0) continue;
      const int p = c.point[first];
      const float d1 = d2.at<float>(q, 0);
      bool pass = true;
      for (int j = 1; j < nn.cols; ++j) {
        const int other = nn.at<int>(q, j);
        if (other < 0) break;
        if (c.point[other] != p) {
          pass = d1 < r2 * d2.at<float>(q, j);
          break;
        }
      }
      if (!pass) continue;
      auto it = best.find(p);
      if (it == best.end() || d1 < it->second.first) best[p] = {d1, q};
    }
    for (const auto& [p, dq] : best) out.emplace_back(dq.second, p);
    return out;
  }

  // One pass of SIFT at `contrast`, matching, P3P inside USAC and LM refinement.
  struct Pass {
    std::optional<Pose> pose;  // where PnP kept enough inliers; `why` otherwise
    std::string why;
    int correspondences = 0, inliers = 0;
    double features_ms = 0, matching_ms = 0, pnp_ms = 0, refine_ms = 0;
  };
  Pass solve(const Image& rgb, double contrast, const std::shared_future<Candidates>& candidates) const {
    Pass out;
    auto t0 = Clock::now();
    const Features f = extract_features(rgb, index.max_features, contrast);
    const cv::Mat qf = descriptors_as_float(f.descriptors);
    out.features_ms = ms_since(t0);
    if (f.size() == 0) {
      out.why = "no local features";
      return out;
    }

    t0 = Clock::now();
    std::vector<cv::Point3d> obj;
    std::vector<cv::Point2d> img;
    for (const auto& [q, point] : match(candidates.get(), qf)) {
      const Eigen::Vector3d& X = index.xyz[point];
      obj.emplace_back(X.x(), X.y(), X.z());
      img.emplace_back(f.xy[q].x(), f.xy[q].y());
    }
    out.correspondences = int(obj.size());
    out.matching_ms = ms_since(t0);
    if (int(obj.size()) < std::max(4, options.min_inliers)) {
      out.why = "too few 2D-3D matches (" + std::to_string(obj.size()) + ")";
      return out;
    }

    // P3P inside USAC: uniform sampling, MSAC score, inner local optimisation.
    t0 = Clock::now();
    const Intrinsics& K = index.intrinsics;
    const cv::Matx33d Km(K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1);
    cv::UsacParams usac;
    usac.threshold = options.ransac_px;
    usac.confidence = 0.9999;
    usac.maxIterations = 10000;
    usac.loMethod = cv::LOCAL_OPTIM_INNER_LO;
    usac.loIterations = 10;
    usac.loSampleSize = 14;
    usac.score = cv::SCORE_METHOD_MSAC;
    usac.sampler = cv::SAMPLING_UNIFORM;
    usac.randomGeneratorState = 0x5eed;
    usac.isParallel = false;
    cv::Mat rvec, tvec;
    std::vector<int> inliers;
    bool found = false;
    try {
      found = cv::solvePnPRansac(obj, img, Km, cv::noArray(), rvec, tvec, inliers, usac);
    } catch (const cv::Exception&) {
      found = false;  // degenerate configurations
    }
    out.pnp_ms = ms_since(t0);
    if (!found || int(inliers.size()) < options.min_inliers) {
      out.why = "PnP found " + std::to_string(inliers.size()) + " inliers of " + std::to_string(obj.size()) +
                " matches (needs " + std::to_string(options.min_inliers) + ")";
      return out;
    }

    // Levenberg-Marquardt on the inliers with a shrinking threshold: at 12 px a wrong match to a
    // neighbouring stud of a repeated texture is an "inlier" and pulls a least-squares fit.
    t0 = Clock::now();
    const Pose pose = refine(obj, img, inliers, Km, rvec, tvec, options.ransac_px, options.min_inliers);
    out.inliers = int(count_inliers(obj, img, pose, K, options.ransac_px).size());
    out.refine_ms = ms_since(t0);
    if (out.inliers < options.min_inliers || !pose.R.allFinite() || !pose.t.allFinite()) {
      out.why = "refined pose keeps " + std::to_string(out.inliers) + " inliers";
      return out;
    }
    out.pose = pose;
    return out;
  }

  std::vector<cv::Mat> floats;  // per reference: float descriptors of its triangulated keypoints
};

Localizer::Localizer(const fs::path& sparse_dir, const LocalizerOptions& options) : impl_(std::make_unique<Impl>()) {
  impl_->options = options;
  impl_->sparse_dir = sparse_dir;
  impl_->index = read_index(sparse_dir / kIndexFile);
  if (impl_->index.references.empty()) fail_file(sparse_dir / kIndexFile, "no reference views in the model");
  for (const IndexedReference& r : impl_->index.references) impl_->floats.push_back(descriptors_as_float(r.descriptors));
}

Localizer::~Localizer() = default;

const Intrinsics& Localizer::intrinsics() const { return impl_->index.intrinsics; }

std::vector<Pose> Localizer::reference_poses() const {
  std::vector<Pose> poses;
  for (const IndexedReference& r : impl_->index.references) poses.push_back(r.cam_from_world);
  return poses;
}

Localization Localizer::localize(const Image& input) const {
  const auto t_start = Clock::now();
  const Impl& m = *impl_;
  const Intrinsics& K = m.index.intrinsics;
  Localization out;
  auto finish = [&](Localization& l) -> Localization {
    l.ms = ms_since(t_start);
    return l;
  };
  auto fail = [&](const std::string& why) {
    out.status = "failed";
    out.message = why;
    return finish(out);
  };
  try {
    auto t0 = Clock::now();
    const Prepared p = prepare(input, K);
    if (!p.ok) return fail(p.message);
    const std::vector<float> global = global_descriptor(p.rgb);
    if (is_uniform(global)) return fail("blank image: no features to localise");
    const std::vector<int> top = m.retrieve(global);
    out.retrieval_ms = ms_since(t0);
    const IndexedReference& top1 = m.index.references[top[0]];
    out.top_reference = top1.name;
    for (int r : top) out.retrieved.push_back(m.index.references[r].cam_from_world);
    auto fallback = [&](const std::string& why) {
      out.status = "fallback";
      out.cam_from_world = top1.cam_from_world;
      out.message = why + "; pose of the top-1 reference " + top1.name;
      return finish(out);
    };

    // The retrieved references' index is built on a second thread while SIFT runs on this one:
    // the two take comparable time and neither needs the other.
    const std::shared_future<Impl::Candidates> candidates =
        std::async(std::launch::async, [&m, &top] { return m.candidates(top); }).share();
    // A fast pass; where it leaves few inliers, a thorough one with the references' own
    // contrast threshold, and the pose with more inliers.
    Impl::Pass pass = m.solve(p.rgb, kQueryContrast, candidates);
    out.feature_passes = 1;
    auto add_times = [&out](const Impl::Pass& from) {
      out.features_ms += from.features_ms;
      out.matching_ms += from.matching_ms;
      out.pnp_ms += from.pnp_ms;
      out.refine_ms += from.refine_ms;
    };
    add_times(pass);
    if (pass.inliers < m.options.thorough_below_inliers) {
      Impl::Pass thorough = m.solve(p.rgb, kReferenceContrast, candidates);
      ++out.feature_passes;
      add_times(thorough);
      if (thorough.pose ? (!pass.pose || thorough.inliers > pass.inliers) : !pass.pose) pass = std::move(thorough);
    }
    out.correspondences = pass.correspondences;
    out.inliers = pass.inliers;
    if (!pass.pose) return fallback(pass.why);
    out.status = "pnp";
    out.cam_from_world = *pass.pose;
    return finish(out);
  } catch (const std::exception& e) {
    // Bad content must not throw (e.g. OpenCV rejecting a degenerate image).
    return fail(std::string("localisation error: ") + e.what());
  }
}

}  // namespace splatpose::sfm
