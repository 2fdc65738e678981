// SfM from known poses and query localisation (sfm/), on a small synthetic object with known
// geometry and true query poses.
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <random>
#include <thread>
#include <atomic>
#include <sstream>
#include <fstream>
#include <nlohmann/json.hpp>
#include <opencv2/features2d.hpp>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/madsim.hpp"
#include "engine/dataset/transforms.hpp"
#include "sfm/colmap.hpp"
#include "sfm/features.hpp"
#include "sfm/index.hpp"
#include "sfm/localizer.hpp"
#include "sfm/pairs.hpp"
#include "sfm/reference_model.hpp"
#include "assets/synth/object.hpp"
#include "assets/synth/render.hpp"
#include "assets/synth/plan.hpp"
#include "testkit/testkit.hpp"

namespace fs = std::filesystem;
using namespace splatpose;

namespace {

constexpr std::uint64_t kSeed = 5;
constexpr int kSize = 200;
constexpr int kQueries = 6;

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

// A synthetic object (synth's LEGO-like generator and ray caster) seen by a dense sector of
// the rig: 3 rings x 13 azimuths, 10 degrees apart, and queries at random poses inside the
// sector. At 200 px this overlaps like the full 210-view rig does at 400 px, for a fraction of
// the rendering time.
void make_sector_object(const fs::path& dir, const synth::LegoObject& lego, int queries) {
  const Intrinsics K = synth::intrinsics_for(kSize);
  struct Job {
    std::string name;
    Pose pose;
  };
  std::vector<Job> jobs;
  auto centre = [&](double polar_deg, double az_deg, double radius) {
    const double p = polar_deg * M_PI / 180, a = az_deg * M_PI / 180;
    return Eigen::Vector3d(radius * std::sin(p) * std::cos(a), radius * std::sin(p) * std::sin(a),
                           radius * std::cos(p));
  };
  Transforms tf;
  tf.camera_angle_x = synth::camera_angle_x();
  tf.width = kSize;
  tf.height = kSize;
  for (double polar : {55.0, 70.0, 85.0})
    for (int a = 0; a <= 120; a += 10) {
      const std::string name = "train/good/" + std::to_string(jobs.size());
      jobs.push_back({name + ".png", synth::look_at(centre(polar, a, lego.rig_radius), Eigen::Vector3d::Zero())});
      tf.frames.push_back({name, blender_c2w_from_pose(jobs.back().pose)});
    }
  Transforms qp = tf;
  qp.frames.clear();
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> uni(0, 1);
  for (int n = 0; n < queries; ++n) {
    const double polar = 60 + 20 * uni(rng), az = 15 + 90 * uni(rng), radius = lego.rig_radius + 0.4 * (uni(rng) - 0.5);
    const Eigen::Vector3d target(0.04 * (uni(rng) - 0.5), 0.04 * (uni(rng) - 0.5), 0.04 * (uni(rng) - 0.5));
    const std::string name = "test/good/" + std::to_string(n) + ".png";
    jobs.push_back({name, synth::look_at(centre(polar, az, radius), target, 0.1 * (uni(rng) - 0.5))});
    qp.frames.push_back({name, blender_c2w_from_pose(jobs.back().pose)});
  }
  std::vector<std::thread> pool;
  std::atomic<size_t> next{0};
  for (int t = 0; t < 2; ++t)
    pool.emplace_back([&] {
      for (size_t i; (i = next++) < jobs.size();)
        write_png(dir / jobs[i].name, synth::render_view(lego, synth::View{K, jobs[i].pose}).rgb);
    });
  for (std::thread& t : pool) t.join();
  write_transforms(dir / "transforms.json", tf);
  write_transforms(dir / "ground_truth" / "query_poses.json", qp);
}

// One object and one model for the whole suite (SfM is the slow part).
class Sfm : public ::testing::Test {
 protected:
  // ctest runs every test in its own process: the object and model are made once per build
  // of this executable and shared (testkit::shared_once).
  static void SetUpTestSuite() {
    root_ = new fs::path(testkit::shared_once("sfm-suite", "/proc/self/exe", [](const fs::path& root) {
      make_sector_object(root / "obj", synth::build_object(kSeed, ""), kQueries);
      const MadSimObject obj = open_madsim(root / "obj");
      std::vector<int> refs(obj.references.size());
      for (size_t i = 0; i < refs.size(); ++i) refs[i] = int(i);
      sfm::build_reference_model(obj, refs, root / "model" / "sparse");
    }));
    object_ = new MadSimObject(open_madsim(*root_ / "obj"));
    report_ = new sfm::SfmReport(read_report(sparse() / "report.json"));
    const Transforms gt = read_transforms(*root_ / "obj" / "ground_truth" / "query_poses.json");
    truth_ = new std::map<std::string, Pose>();
    for (const TransformsFrame& f : gt.frames) (*truth_)[f.file_path] = f.pose();
  }
  static sfm::SfmReport read_report(const fs::path& file) {
    const auto j = nlohmann::json::parse(read_text_file(file));
    sfm::SfmReport r;
    r.points = j["points"];
    r.mean_reprojection_px = j["mean_reprojection_px"];
    r.mean_track_length = j["mean_track_length"];
    r.pairs = j["pairs"];
    r.verified_pairs = j["verified_pairs"];
    r.total_ms = j["timing_ms"]["total"];
    return r;
  }
  static void TearDownTestSuite() {
    delete report_;
    delete object_;
    delete truth_;
    delete root_;
  }
  static fs::path sparse() { return *root_ / "model" / "sparse"; }

  static fs::path* root_;
  static MadSimObject* object_;
  static sfm::SfmReport* report_;
  static std::map<std::string, Pose>* truth_;
};
fs::path* Sfm::root_ = nullptr;
MadSimObject* Sfm::object_ = nullptr;
sfm::SfmReport* Sfm::report_ = nullptr;
std::map<std::string, Pose>* Sfm::truth_ = nullptr;

TEST_F(Sfm, WritesTheModelLayoutAndItsReport) {
  for (const char* f : {"database.db", "model/cameras.txt", "model/images.txt", "model/points3D.txt", "references.bin",
                        "pairs.txt", "report.json", "colmap.log"})
    EXPECT_TRUE(fs::is_regular_file(sparse() / f)) << f;
  for (const auto& e : fs::directory_iterator(sparse().parent_path()))
    EXPECT_EQ(e.path().filename().string().find(".tmp-"), std::string::npos) << e.path();
  const sfm::SfmReport& r = *report_;
  std::printf("SfM: %zu points, track %.2f, reprojection %.3f px, %zu/%zu pairs verified, %.0f ms\n", r.points,
              r.mean_track_length, r.mean_reprojection_px, r.verified_pairs, r.pairs, r.total_ms);
  EXPECT_GE(r.points, 500u);
  EXPECT_LT(r.mean_reprojection_px, 1.0);
  EXPECT_GT(r.mean_track_length, 2.5);
  EXPECT_GE(r.verified_pairs, r.pairs / 2);
  // Pairs come from the known poses: at most k per view, never exhaustive.
  EXPECT_LE(r.pairs, 39u * 15u);
  EXPECT_LT(r.pairs, 39u * 38u / 2u);
  const sfm::SparsePoints pts = sfm::read_sparse_points(sparse());
  ASSERT_EQ(pts.xyz.size(), r.points);
  ASSERT_EQ(pts.rgb.size(), r.points);
  // Colours come from the images: the object is not all white or all black.
  double mean = 0;
  for (const auto& c : pts.rgb) mean += c.mean() / double(pts.rgb.size());
  EXPECT_GT(mean, 0.05);
  EXPECT_LT(mean, 0.95);
}

// Each point lies on the true surface: cast the ray from a camera that observed it through its
// projection and compare the first hit with the point.
TEST_F(Sfm, PointsLieOnTheTrueSurface) {
  const synth::LegoObject lego = synth::build_object(kSeed, "");
  const std::vector<sfm::ModelPoint> points = sfm::read_model_points(sparse() / "model" / "points3D.txt");
  ASSERT_FALSE(points.empty());
  std::vector<double> err;
  int misses = 0;
  // Every point, not a sample: the percentiles below sit close enough to their bars that a
  // one-in-three sample of a differently built run crossed one.
  for (const sfm::ModelPoint& p : points) {
    const ReferenceView& v = object_->references[p.track[0].first - 1];  // image ids are reference order + 1
    const synth::View view{object_->intrinsics, v.cam_from_world};
    const Eigen::Vector3d x = v.cam_from_world.R * p.xyz + v.cam_from_world.t;
    ASSERT_GT(x.z(), 0);
    const double u = view.K.fx * x.x() / x.z() + view.K.cx, w = view.K.fy * x.y() / x.z() + view.K.cy;
    synth::SurfacePoint s;
    // Silhouette features (a corner against the white background) triangulate at the edge,
    // where the ray may just miss: counted apart.
    if (!synth::surface_at(lego, view, u, w, s)) {
      ++misses;
      continue;
    }
    err.push_back((Eigen::Vector3d(s.p.x, s.p.y, s.p.z) - p.xyz).norm());
  }
  const double scale = object_->references[0].cam_from_world.center().norm();
  std::sort(err.begin(), err.end());
  ASSERT_FALSE(err.empty());
  const double med = err[err.size() / 2], p75 = err[err.size() * 3 / 4];
  std::printf("surface distance: median %.4f, p75 %.4f, p90 %.4f (camera distance %.2f); %d of %zu miss the object\n",
              med, p75, err[err.size() * 9 / 10], scale, misses, err.size() + misses);
  EXPECT_LT(med, 0.004 * scale);
  EXPECT_LT(p75, 0.01 * scale);
  EXPECT_LT(misses, int(err.size() + misses) / 4);
}


// --- Conventions ------------------------------------------------------------------------

// Keypoints use continuous coordinates (pixel (i, j) centred at (i + 0.5, j + 0.5)): a dark
// Gaussian blob drawn around a known continuous centre is found there.
TEST(SfmConventions, KeypointsAreInContinuousPixelCoordinates) {
  const Eigen::Vector2f c(50.25f, 61.75f);
  Image img(128, 128, 3, 1.0f);
  for (int y = 0; y < 128; ++y)
    for (int x = 0; x < 128; ++x) {
      const float dx = x + 0.5f - c.x(), dy = y + 0.5f - c.y();
      const float v = 1.0f - 0.8f * std::exp(-(dx * dx + dy * dy) / (2 * 3.0f * 3.0f));
      for (int k = 0; k < 3; ++k) img.at(x, y, k) = v;
    }
  const sfm::Features f = sfm::extract_features(img, 100);
  ASSERT_GE(f.size(), 1u);
  float best = 1e9f;
  for (const Eigen::Vector2f& p : f.xy) best = std::min(best, (p - c).norm());
  EXPECT_LT(best, 0.1f) << "OpenCV's integer pixel centres must be shifted by +0.5";
}

// SIFT searches only the bounding box of the non-flat pixels (with a flat margin): a view on a
// white canvas gives the features of the whole image. Two faint specks in the corners make the
// box the whole image without adding a keypoint of their own.
TEST_F(Sfm, SearchingTheContentBoxGivesTheWholeImagesFeatures) {
  constexpr int kCanvas = 2 * kSize, kLeft = 101, kTop = 77;
  for (size_t v = 0; v < object_->references.size(); v += 9) {
    const Image view = load_rgb(*object_, object_->references[v].image_path);
    Image cropped(kCanvas, kCanvas, 3, 1.0f);
    for (int y = 0; y < kSize; ++y)
      for (int x = 0; x < kSize; ++x)
        for (int k = 0; k < 3; ++k) cropped.at(kLeft + x, kTop + y, k) = view.at(x, y, k);
    Image whole = cropped;
    for (int k = 0; k < 3; ++k) {
      whole.at(0, 0, k) = 0.98f;
      whole.at(kCanvas - 1, kCanvas - 1, k) = 0.98f;
    }
    const cv::Rect box = sfm::content_box(cropped);
    EXPECT_LT(box.area(), kCanvas * kCanvas * 3 / 4) << "the crop is not exercised";
    EXPECT_EQ(sfm::content_box(whole), cv::Rect(0, 0, kCanvas, kCanvas));
    const sfm::Features a = sfm::extract_features(cropped, 4000), b = sfm::extract_features(whole, 4000);
    ASSERT_GT(a.size(), 50u);
    int same = 0;
    for (size_t i = 0; i < a.size(); ++i)
      for (size_t j = 0; j < b.size(); ++j)
        if ((a.xy[i] - b.xy[j]).norm() < 1e-3f && std::abs(a.scale[i] - b.scale[j]) < 1e-3f &&
            cv::norm(a.descriptors.row(int(i)), b.descriptors.row(int(j)), cv::NORM_L1) <= 128) {
          ++same;
          break;
        }
    std::printf("view %zu: box %dx%d at (%d, %d); %zu / %zu keypoints, %d the same\n", v, box.width, box.height, box.x,
                box.y, a.size(), b.size(), same);
    EXPECT_GE(same, int(0.97 * double(b.size())));
    EXPECT_NEAR(double(a.size()), double(b.size()), 0.03 * double(b.size()));
  }
}

// The reference poses of transforms.json (Blender camera-to-world) become OpenCV world-to-camera
// poses, and a surface point seen through continuous pixel (u, v) projects back to (u, v) with
// the principal point at (W/2, H/2).
TEST_F(Sfm, PosesAndPixelCentresAgreeWithTheRenderer) {
  const synth::LegoObject lego = synth::build_object(kSeed, "");
  const Transforms tf = read_transforms(*root_ / "obj" / "transforms.json");
  const Intrinsics& K = object_->intrinsics;
  EXPECT_DOUBLE_EQ(K.cx, kSize / 2.0);
  int checked = 0;
  for (size_t i = 0; i < tf.frames.size(); i += 7) {
    const Pose pose = pose_from_blender_c2w(tf.frames[i].c2w_blender);
    const synth::View view{K, pose};
    for (double u = 40.5; u < kSize - 40; u += 17.25)
      for (double v = 40.25; v < kSize - 40; v += 13.5) {
        synth::SurfacePoint s;
        if (!synth::surface_at(lego, view, u, v, s)) continue;
        const Eigen::Vector3d x = pose.R * Eigen::Vector3d(s.p.x, s.p.y, s.p.z) + pose.t;
        EXPECT_GT(x.z(), 0);
        EXPECT_NEAR(K.fx * x.x() / x.z() + K.cx, u, 2e-3);
        EXPECT_NEAR(K.fy * x.y() / x.z() + K.cy, v, 2e-3);
        // Blender looks down -z: the point is in front of the camera along -z of c2w.
        const Eigen::Vector4d xb = tf.frames[i].c2w_blender.inverse() * Eigen::Vector4d(s.p.x, s.p.y, s.p.z, 1);
        EXPECT_LT(xb.z(), 0);
        ++checked;
      }
  }
  EXPECT_GT(checked, 20);
}

// COLMAP keeps the known poses (held fixed) and the camera (PINHOLE, principal point W/2, H/2).
TEST_F(Sfm, ColmapModelKeepsKnownPosesAndCamera) {
  const auto images = sfm::read_model_images(sparse() / "model" / "images.txt");
  ASSERT_EQ(images.size(), object_->references.size());
  for (const auto& [id, im] : images) {
    const ReferenceView& v = object_->references[id - 1];
    EXPECT_EQ(im.name, v.name);
    EXPECT_LT(rotation_error_deg(im.cam_from_world, v.cam_from_world), 1e-5);
    EXPECT_LT((im.cam_from_world.t - v.cam_from_world.t).norm(), 1e-6);
  }
  std::ifstream cams(sparse() / "model" / "cameras.txt");
  std::string line;
  while (std::getline(cams, line) && (line.empty() || line[0] == '#')) {
  }
  std::istringstream in(line);
  int id = 0, w = 0, h = 0;
  std::string model;
  double fx, fy, cx, cy;
  in >> id >> model >> w >> h >> fx >> fy >> cx >> cy;
  EXPECT_EQ(model, "PINHOLE");
  EXPECT_EQ(w, kSize);
  EXPECT_NEAR(fx, object_->intrinsics.fx, 1e-9);
  EXPECT_NEAR(cx, kSize / 2.0, 1e-9);
  EXPECT_NEAR(cy, kSize / 2.0, 1e-9);
}

// poses.json: q/t in OpenCV axes, transform_matrix = the Blender c2w of transforms.json.
// --- Localisation -----------------------------------------------------------------------

TEST_F(Sfm, InProcessLocalisationMatchesTruePoses) {
  const sfm::Localizer loc(sparse());
  EXPECT_EQ(loc.intrinsics().width, kSize);
  std::vector<double> rot, centre;
  int pnp = 0;
  for (const QueryImage& q : object_->queries) {
    const sfm::Localization l = loc.localize(load_rgb(*object_, q.image_path));
    const Pose& t = truth_->at(q.name);
    std::printf("%s: %s (%s), %d inliers, %.3f deg, %.3f %%, %.1f ms\n", q.name.c_str(), l.status.c_str(), l.message.c_str(), l.inliers,
                rotation_error_deg(l.cam_from_world, t),
                centre_error_pct(l.cam_from_world, t), l.ms);
    if (l.status != "pnp") continue;
    ++pnp;
    EXPECT_GE(l.inliers, 15);
    EXPECT_TRUE(l.message.empty());
    rot.push_back(rotation_error_deg(l.cam_from_world, t));
    centre.push_back(centre_error_pct(l.cam_from_world, t));
  }
  const int n = int(object_->queries.size());
  ASSERT_EQ(n, kQueries);
  EXPECT_GE(pnp, n - 1);
  EXPECT_LT(median(rot), 0.5);
  EXPECT_LT(median(centre), 1.0);
  EXPECT_LT(*std::max_element(rot.begin(), rot.end()), 5.0);
}

// A first feature pass that keeps fewer than thorough_below_inliers inliers is followed by a
// second at the references' contrast, and the pose with more inliers is kept.
TEST_F(Sfm, ThoroughFeaturePassWhereTheFastOneKeepsFewInliers) {
  sfm::LocalizerOptions fast_only, both;
  fast_only.thorough_below_inliers = 0;
  both.thorough_below_inliers = 1 << 30;
  const sfm::Localizer one(sparse(), fast_only), two(sparse(), both);
  int more = 0;
  for (const QueryImage& q : object_->queries) {
    const Image rgb = load_rgb(*object_, q.image_path);
    const sfm::Localization a = one.localize(rgb), b = two.localize(rgb);
    EXPECT_EQ(a.feature_passes, 1) << q.name;
    EXPECT_EQ(b.feature_passes, 2) << q.name;
    if (a.status != "pnp") continue;
    ASSERT_EQ(b.status, "pnp") << q.name << ": " << b.message;
    EXPECT_GE(b.inliers, a.inliers) << q.name;
    EXPECT_LT(rotation_error_deg(b.cam_from_world, truth_->at(q.name)), 1.0) << q.name;
    more += b.inliers > a.inliers;
  }
  EXPECT_GT(more, 0) << "the thorough pass never found more inliers: it did not run";
}

// The same query gives the same pose, bit for bit, whether localised again or on several
// threads at once (RANSAC samples by index, the KD-trees are seeded, SIFT's keypoints sorted).
TEST_F(Sfm, LocalisationRepeatsExactlyAcrossCallsAndThreads) {
  const sfm::Localizer loc(sparse());
  std::vector<Image> images;
  for (const QueryImage& q : object_->queries) images.push_back(load_rgb(*object_, q.image_path));
  std::vector<sfm::Localization> first;
  for (const Image& im : images) first.push_back(loc.localize(im));
  std::vector<std::vector<sfm::Localization>> again(3);
  std::vector<std::thread> threads;
  for (auto& out : again)
    threads.emplace_back([&] {
      for (const Image& im : images) out.push_back(loc.localize(im));
    });
  for (std::thread& t : threads) t.join();
  for (const auto& run : again)
    for (size_t i = 0; i < images.size(); ++i) {
      EXPECT_EQ(run[i].status, first[i].status) << i;
      EXPECT_EQ(run[i].inliers, first[i].inliers) << i;
      EXPECT_EQ(run[i].correspondences, first[i].correspondences) << i;
      EXPECT_TRUE(run[i].cam_from_world.R == first[i].cam_from_world.R) << i;
      EXPECT_TRUE(run[i].cam_from_world.t == first[i].cam_from_world.t) << i;
    }
}

// A query at twice the size (same aspect) is resized to the model's camera; grey works too.
TEST_F(Sfm, ResizedAndGreyQueriesLocalise) {
  const sfm::Localizer loc(sparse());
  const QueryImage& q = object_->queries[0];
  const Pose& t = truth_->at(q.name);
  const Image rgb = load_rgb(*object_, q.image_path);
  const sfm::Localization big = loc.localize(resize_image(rgb, 2 * kSize, 2 * kSize));
  ASSERT_EQ(big.status, "pnp") << big.message;
  EXPECT_LT(rotation_error_deg(big.cam_from_world, t), 1.0);
  Image grey(rgb.width, rgb.height, 1);
  for (int y = 0; y < rgb.height; ++y)
    for (int x = 0; x < rgb.width; ++x)
      grey.at(x, y, 0) = 0.299f * rgb.at(x, y, 0) + 0.587f * rgb.at(x, y, 1) + 0.114f * rgb.at(x, y, 2);
  const sfm::Localization g = loc.localize(grey);
  ASSERT_EQ(g.status, "pnp") << g.message;
  EXPECT_LT(rotation_error_deg(g.cam_from_world, t), 1.0);
}

TEST_F(Sfm, ColmapPathAgreesWithInProcess) {
  const sfm::Localizer loc(sparse());
  std::vector<fs::path> paths;
  for (const QueryImage& q : object_->queries) paths.push_back(q.image_path);
  const std::vector<sfm::Localization> cm = sfm::localize_with_colmap(sparse(), paths);
  ASSERT_EQ(cm.size(), paths.size());
  int both = 0, colmap_pnp = 0;
  std::vector<double> diff, err;
  for (size_t i = 0; i < paths.size(); ++i) {
    const sfm::Localization l = loc.localize(load_rgb(*object_, paths[i]));
    const Pose& t = truth_->at(object_->queries[i].name);
    if (cm[i].status == "pnp") {
      ++colmap_pnp;
      EXPECT_GT(cm[i].inliers, 15);
      err.push_back(rotation_error_deg(cm[i].cam_from_world, t));
    } else {
      EXPECT_EQ(cm[i].status, "fallback");
    }
    if (cm[i].status == "pnp" && l.status == "pnp") {
      ++both;
      diff.push_back(rotation_error_deg(cm[i].cam_from_world, l.cam_from_world));
      EXPECT_LT((cm[i].cam_from_world.center() - l.cam_from_world.center()).norm(), 0.05 * t.center().norm());
    }
  }
  std::printf("colmap: %d/%zu registered, median error %.3f deg; median difference to in-process %.3f deg\n",
              colmap_pnp, paths.size(), median(err), median(diff));
  EXPECT_GE(colmap_pnp, int(paths.size()) - 1);
  EXPECT_GE(both, int(paths.size()) - 2);
  EXPECT_LT(median(diff), 0.5);
  EXPECT_LT(median(err), 0.5);
}

// --- Bad input --------------------------------------------------------------------------

TEST_F(Sfm, BadQueriesGetAStatusNotACrash) {
  const sfm::Localizer loc(sparse());
  const sfm::Localization blank = loc.localize(Image(kSize, kSize, 3, 1.0f));
  EXPECT_EQ(blank.status, "failed");
  EXPECT_NE(blank.message.find("blank"), std::string::npos) << blank.message;

  const sfm::Localization empty = loc.localize(Image());
  EXPECT_EQ(empty.status, "failed");

  std::mt19937 rng(3);
  std::uniform_real_distribution<float> uni(0, 1);
  Image wide(kSize, kSize / 2, 3);
  for (float& v : wide.pixels) v = uni(rng);
  const sfm::Localization w = loc.localize(wide);
  EXPECT_EQ(w.status, "failed");
  EXPECT_NE(w.message.find("aspect"), std::string::npos) << w.message;

  // Unrelated content: noise has features but nothing that matches the object.
  Image noise(kSize, kSize, 3);
  for (float& v : noise.pixels) v = uni(rng);
  const sfm::Localization n = loc.localize(noise);
  EXPECT_EQ(n.status, "fallback") << n.message;
  EXPECT_FALSE(n.message.empty());
  EXPECT_FALSE(n.top_reference.empty());

  // The COLMAP path: a blank PNG and a file that is not an image, beside a real query.
  const fs::path dir = testkit::temp_dir("bad-queries");
  write_png(dir / "blank.png", Image(kSize, kSize, 3, 1.0f));
  write_text_atomically(dir / "garbage.png", "not a png");
  const std::vector<sfm::Localization> cm =
      sfm::localize_with_colmap(sparse(), {dir / "blank.png", dir / "garbage.png", object_->queries[0].image_path});
  ASSERT_EQ(cm.size(), 3u);
  EXPECT_EQ(cm[0].status, "failed");
  EXPECT_EQ(cm[1].status, "failed");
  EXPECT_NE(cm[1].message.find("garbage.png"), std::string::npos) << cm[1].message;
  EXPECT_EQ(cm[2].status, "pnp") << cm[2].message;
}

TEST_F(Sfm, CorruptModelIsAnError) {
  const fs::path dir = testkit::temp_dir("corrupt");
  EXPECT_THROW(sfm::Localizer{dir}, Error);
  try {
    sfm::Localizer l(dir);
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("references.bin"), std::string::npos) << e.what();
  }
  EXPECT_THROW(sfm::read_sparse_points(dir), Error);
  const std::string bytes = read_text_file(sparse() / "references.bin");
  write_text_atomically(dir / "references.bin", bytes.substr(0, bytes.size() / 2));
  EXPECT_THROW(sfm::Localizer{dir}, Error);
  write_text_atomically(dir / "references.bin", "definitely not an index");
  EXPECT_THROW(sfm::Localizer{dir}, Error);
  fs::create_directories(dir / "model");
  write_text_atomically(dir / "model" / "points3D.txt", "1 0.5 zero 1 2 3 4\n");
  EXPECT_THROW(sfm::read_sparse_points(dir), Error);
  EXPECT_THROW(sfm::localize_with_colmap(dir, {object_->queries[0].image_path}), Error);
}

TEST_F(Sfm, MissingColmapNamesItAndTheFix) {
  const fs::path out = testkit::temp_dir("no-colmap") / "sparse";
  sfm::SfmOptions o;
  o.colmap = "/nonexistent/colmap";
  try {
    sfm::build_reference_model(*object_, {0, 1, 2}, out, o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("/nonexistent/colmap"), std::string::npos) << what;
    EXPECT_NE(what.find("apt install colmap"), std::string::npos) << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
  }
  EXPECT_FALSE(fs::exists(out));
  o.colmap = "colmap-not-installed-anywhere";
  EXPECT_THROW(sfm::build_reference_model(*object_, {0, 1, 2}, out, o), Error);
  sfm::LocalizerOptions lo;
  lo.colmap = "/nonexistent/colmap";
  EXPECT_THROW(sfm::localize_with_colmap(sparse(), {object_->queries[0].image_path}, lo), Error);
}

// Too few points (here: a bar no model meets) is the references' fault, not COLMAP's: one
// line that counts what was found and says what to do, and no model left behind.
// File names with spaces (COLMAP's pair lists and text models split on them) build a
// model, keep their names in the index, and localise through COLMAP.
TEST_F(Sfm, ReferenceNamesWithSpacesWork) {
  MadSimObject spaced = *object_;
  for (ReferenceView& r : spaced.references) r.name = "train/good views/view " + r.name;
  const fs::path out = testkit::temp_dir("spaces") / "sparse";
  std::vector<int> refs(spaced.references.size());
  for (std::size_t i = 0; i < refs.size(); ++i) refs[i] = int(i);
  const sfm::SfmReport report = sfm::build_reference_model(spaced, refs, out);
  EXPECT_GT(report.points, report_->points / 2);
  const sfm::ReferenceIndex index = sfm::read_index(out / sfm::kIndexFile);
  EXPECT_EQ(index.references.front().name, spaced.references.front().name);
  const auto images = sfm::read_model_images(out / "model" / "images.txt");
  EXPECT_EQ(images.at(1).name, "reference-1.png");
  const std::vector<sfm::Localization> cm = sfm::localize_with_colmap(out, {object_->queries.front().image_path});
  ASSERT_EQ(cm.size(), 1u);
  EXPECT_EQ(cm[0].status, "pnp") << cm[0].message;
}

TEST_F(Sfm, TooFewPointsSaysTheViewsOverlapTooLittle) {
  const fs::path out = testkit::temp_dir("few-points") / "sparse";
  sfm::SfmOptions o;
  o.min_points = 1000000;
  try {
    sfm::build_reference_model(*object_, {0, 1, 2}, out, o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find(out.string() + ": SfM triangulated only "), std::string::npos) << what;
    EXPECT_NE(what.find("from 3 reference views"), std::string::npos) << what;
    EXPECT_NE(what.find("1000000 points needed"), std::string::npos) << what;
    EXPECT_NE(what.find("train on more of them"), std::string::npos) << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
  }
  EXPECT_FALSE(fs::exists(out));
}

// A failing COLMAP command reports its last lines; a hanging one is killed at the timeout.
TEST_F(Sfm, ColmapFailureAndTimeoutAreReported) {
  const fs::path dir = testkit::temp_dir("fake-colmap");
  const fs::path fail = dir / "fail.sh", hang = dir / "hang.sh";
  write_text_atomically(fail, "#!/bin/sh\necho 'F1213 database.cc:42] boom: bad database'\nexit 3\n");
  write_text_atomically(hang, "#!/bin/sh\nsleep 30\n");
  fs::permissions(fail, fs::perms::owner_all);
  fs::permissions(hang, fs::perms::owner_all);
  sfm::SfmOptions o;
  o.colmap = fail.string();
  try {
    sfm::build_reference_model(*object_, {0, 1, 2}, dir / "a", o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("boom: bad database"), std::string::npos) << what;
    EXPECT_NE(what.find("exit 3"), std::string::npos) << what;
    EXPECT_NE(what.find("database_creator"), std::string::npos) << what;
    // The log the message names is there to read.
    EXPECT_NE(what.find("log " + (dir / "a.colmap.log").string()), std::string::npos) << what;
    EXPECT_NE(read_text_file(dir / "a.colmap.log").find("boom: bad database"), std::string::npos);
  }
  EXPECT_FALSE(fs::exists(dir / "a"));
  o.colmap = hang.string();
  o.colmap_timeout_s = 1;
  const auto t0 = std::chrono::steady_clock::now();
  try {
    sfm::build_reference_model(*object_, {0, 1, 2}, dir / "b", o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("timed out"), std::string::npos) << e.what();
  }
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 15.0);
}

// COLMAP 3.8's point_triangulator aborts in bundle adjustment when it has no points (a fake
// COLMAP replays that abort here, and passes every other command to the real one). With the
// poses known, nothing triangulated is a model without points; an abort after some points
// did triangulate is an error that names the likely cause.
TEST_F(Sfm, BundleAdjustmentAbortOnNoPointsGivesAnEmptyModel) {
  const fs::path dir = testkit::temp_dir("ba-abort");
  auto fake = [&](int points) {
    const fs::path script = dir / ("colmap-" + std::to_string(points) + ".sh");
    write_text_atomically(script, "#!/bin/sh\nif [ \"$1\" = point_triangulator ]; then\n"
                                  "  echo '  => Triangulated " + std::to_string(points) + " points'\n"
                                  "  echo 'F1220 sfm.cc:473] Check failed: bundle_adjuster.Solve(&reconstruction)'\n"
                                  "  kill -ABRT $$\nfi\nexec colmap \"$@\"\n");
    fs::permissions(script, fs::perms::owner_all);
    return script.string();
  };
  sfm::SfmOptions o;
  o.min_points = 0;
  o.colmap = fake(0);
  const sfm::SfmReport report = sfm::build_reference_model(*object_, {0, 1, 2, 3}, dir / "none", o);
  EXPECT_EQ(report.points, 0u);
  EXPECT_EQ(report.mean_track_length, 0);
  EXPECT_TRUE(sfm::read_sparse_points(dir / "none").xyz.empty());
  EXPECT_EQ(sfm::read_model_images(dir / "none" / "model" / "images.txt").size(), 4u) << "the known poses stay";
  EXPECT_EQ(sfm::read_index(dir / "none" / sfm::kIndexFile).references.size(), 4u);

  // Some points, then the abort: without points to demand (min_points 0, as train sets)
  // the model has none; with a minimum it is an error naming the likely cause.
  o.colmap = fake(7);
  EXPECT_EQ(sfm::build_reference_model(*object_, {0, 1, 2, 3}, dir / "few", o).points, 0u);
  o.min_points = 1;
  try {
    sfm::build_reference_model(*object_, {0, 1, 2, 3}, dir / "some", o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("aborted in bundle adjustment with few points"), std::string::npos) << what;
    EXPECT_NE(what.find("overlap too little"), std::string::npos) << what;
    EXPECT_TRUE(fs::exists(dir / "some.colmap.log")) << what;
  }
  EXPECT_FALSE(fs::exists(dir / "some"));
}

// Ctrl-C (the stop flag the train verb's signal handler sets): SfM stops between images,
// and a COLMAP command, which runs in its own process group and never sees the terminal's
// signal, is killed within a poll instead of running to its end.
TEST_F(Sfm, StopFlagEndsSfmAndKillsARunningColmap) {
  const fs::path dir = testkit::temp_dir("stop-sfm");
  std::atomic<bool> stop{true};
  sfm::SfmOptions o;
  o.stop = &stop;
  try {
    sfm::build_reference_model(*object_, {0, 1, 2}, dir / "a", o);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("interrupted"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(dir / "a" / "model"));

  const fs::path hang = dir / "hang.sh";
  write_text_atomically(hang, "#!/bin/sh\nsleep 30\n");
  fs::permissions(hang, fs::perms::owner_all);
  stop = false;
  std::thread later([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    stop = true;
  });
  const auto t0 = std::chrono::steady_clock::now();
  try {
    sfm::run_colmap(hang.string(), {}, dir / "colmap.log", 900, &stop);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("interrupted while COLMAP ran"), std::string::npos) << e.what();
  }
  later.join();
  EXPECT_LT(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(), 10.0);
}

TEST_F(Sfm, PairsComeFromTheKnownPoses) {
  std::vector<Pose> poses;
  for (const ReferenceView& v : object_->references) poses.push_back(v.cam_from_world);
  const auto pairs = sfm::similar_pairs(poses, 4);
  // Every view is in at least 4 pairs, and each pair joins nearby viewing directions.
  std::vector<int> degree(poses.size(), 0);
  for (const auto& [i, j] : pairs) {
    ASSERT_LT(i, j);
    ++degree[i];
    ++degree[j];
    const double angle = std::acos(std::clamp(poses[i].R.row(2).dot(poses[j].R.row(2)), -1.0, 1.0)) * 180 / M_PI;
    EXPECT_LT(angle, 60.0);
  }
  for (int d : degree) EXPECT_GE(d, 4);
  EXPECT_LE(pairs.size(), poses.size() * 4);
}

// --- CLI --------------------------------------------------------------------------------

TEST_F(Sfm, LocalizeVerbWritesPosesForFoldersAndFiles) {
  const fs::path out = testkit::temp_dir("cli") / "poses.json";
  const fs::path good = *root_ / "obj" / "test" / "good";
  // A folder and a file given directly (a copy elsewhere: the same file twice is listed once).
  const fs::path single = testkit::temp_dir("cli_single") / "1.png";
  fs::copy_file(good / "1.png", single, fs::copy_options::overwrite_existing);
  const testkit::CliResult r = testkit::run_cli({"localize", "--model", (*root_ / "model").string(), "--images",
                                                 good.string(), single.string(), "--out", out.string()});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto j = nlohmann::json::parse(read_text_file(out));
  ASSERT_EQ(j["images"].size(), size_t(kQueries + 1));
  EXPECT_EQ(j["images"][0]["name"], (good / "0.png").string());
  EXPECT_EQ(j["images"][kQueries]["name"], single.string());
  for (const auto& e : j["images"]) {
    EXPECT_EQ(e["status"], "pnp");
    EXPECT_EQ(e["transform_matrix"].size(), 4u);
    EXPECT_GT(e["ms"].get<double>(), 0.0);
  }
  const testkit::CliResult missing =
      testkit::run_cli({"localize", "--model", (*root_ / "nothing").string(), "--images", good.string(), "--out",
                        out.string() + ".2"});
  EXPECT_EQ(missing.exit_code, 1) << missing.output;
  EXPECT_FALSE(fs::exists(out.string() + ".2"));
  const testkit::CliResult usage = testkit::run_cli({"localize", "--model", (*root_ / "model").string()});
  EXPECT_EQ(usage.exit_code, 2) << usage.output;
}

}  // namespace
