// Photometric pose refinement (engine/pose/): the step's algebra, the camera gradient
// against central finite differences of the device loss, and recovery of known poses.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <optional>
#include <string>

#include "engine/core/hash64.hpp"
#include "engine/core/rng.hpp"
#include "engine/pose/object_twist.hpp"
#include "engine/pose/refiner.hpp"
#include "engine/pose/view_bank.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/model.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;

namespace {

class Pose6 : public testkit::DeviceTest {};

// A camera 3 units from the origin looking at it from the direction `from`.
Pose looking_at_origin(const Eigen::Vector3d& from) {
  const Eigen::Vector3d z = -from.normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d::UnitY()).normalized();
  const Eigen::Vector3d y = z.cross(x);
  Pose p;
  p.R.row(0) = x.transpose();
  p.R.row(1) = y.transpose();
  p.R.row(2) = z.transpose();
  p.t = -p.R * (3.0 * from.normalized());
  return p;
}

// A cloud of coloured Gaussians around the origin (the random renderer scene, placed in
// front of a camera looking at the origin): an object to orbit.
splat::GaussianModel object(std::uint64_t seed, int sh_degree) {
  splat::RandomSceneOptions o;
  o.camera = looking_at_origin({0, 0, 1});
  o.depth_min = 2.3;
  o.depth_max = 3.7;
  o.tan_half_x = o.tan_half_y = 0.22;
  o.log_scale_mean = -2.6;
  return splat::random_scene(seed, 400, sh_degree, o);
}

// object() on the device, with what renders it and a refiner for it.
struct Scene {
  Scene(const gpu::Context& ctx, std::uint64_t seed, int sh_degree)
      : model(object(seed, sh_degree)), device(ctx), renderer(ctx), refiner(ctx, model) {
    device.upload(model);
  }
  Image view(const Intrinsics& camera, const Pose& pose) { return renderer.render(device, camera, pose).rgb; }
  pose::Refinement refine(const Intrinsics& camera, const Image& target, const std::vector<Pose>& starts) {
    return refiner.refine(renderer, device, camera, target, starts);
  }
  double evaluate(const Intrinsics& camera, const Image& target, const Pose& pose, pose::Vector6d* gradient = nullptr) {
    return refiner.evaluate(renderer, device, camera, target, pose, gradient);
  }
  splat::GaussianModel model;
  render::DeviceModel device;
  render::Renderer renderer;
  pose::PoseRefiner refiner;
};

Pose orbit(const Pose& p, const Eigen::Vector3d& axis, double degrees, const Eigen::Vector3d& shift) {
  pose::ObjectFrame f;
  f.scale = 3;
  pose::Vector6d xi;
  xi << axis.normalized() * degrees * M_PI / 180, shift;
  return pose::apply_twist(p, f, xi);
}

}  // namespace

TEST(ObjectTwist, RotatesAboutTheCentreAndTranslatesInItsUnit) {
  const Pose p = looking_at_origin({0.3, 0.4, 1});
  pose::ObjectFrame f{Eigen::Vector3d(0.1, -0.2, 0.05), 2.5};
  const Eigen::Vector3d c = p.R * f.centre_world + p.t;
  pose::Vector6d xi = pose::Vector6d::Zero();
  const Pose same = pose::apply_twist(p, f, xi);
  EXPECT_LT((same.R - p.R).norm(), 1e-12);
  EXPECT_LT((same.t - p.t).norm(), 1e-12);
  xi << 0.2, -0.1, 0.3, 0, 0, 0;
  const Pose turned = pose::apply_twist(p, f, xi);
  EXPECT_LT((turned.R * f.centre_world + turned.t - c).norm(), 1e-12);  // the centre stays put
  EXPECT_NEAR(rotation_error_deg(turned, p), std::sqrt(0.14) * 180 / M_PI, 1e-6);
  xi << 0, 0, 0, 0.1, 0.2, -0.3;
  const Pose moved = pose::apply_twist(p, f, xi);
  EXPECT_LT((moved.R * f.centre_world + moved.t - (c + 2.5 * Eigen::Vector3d(0.1, 0.2, -0.3))).norm(), 1e-12);
}

TEST(ObjectTwist, FrameIsTheMedianAndItsDistance) {
  const std::vector<float> xyz = {0, 0, 0, 1, 5, -1, 2, 1, 1, 100, 2, 0, 3, 3, 3};
  const Pose p = looking_at_origin({0, 0, 1});
  const pose::ObjectFrame f = pose::object_frame(p, pose::object_centre(xyz));
  EXPECT_EQ(f.centre_world, Eigen::Vector3d(2, 2, 0));
  EXPECT_NEAR(f.scale, (p.R * Eigen::Vector3d(2, 2, 0) + p.t).norm(), 1e-12);
}

// The camera gradient (every Gaussian moved and turned by the inverse motion) against
// central differences of the same device loss along each step coordinate, at SH degree 0
// (where the two are the same function) and 3, a render 4 deg from the target's view.
TEST_F(Pose6, GradientMatchesFiniteDifferencesOfTheLoss) {
  for (int sh : {0, 3}) {
    for (std::uint64_t seed : {1, 2, 3}) {
      SCOPED_TRACE("seed " + std::to_string(seed) + ", SH degree " + std::to_string(sh));
      Scene scene(ctx(), seed, sh);
      const Intrinsics cam = testkit::camera_for(64, 48);
      const Pose truth = looking_at_origin({0.2, 0.1, 1});
      const Image target = scene.view(cam, truth);
      const Pose at = orbit(truth, {1, 2, 0.5}, 4, {0.01, -0.01, 0.02});
      pose::Vector6d g;
      scene.evaluate(cam, target, at, &g);
      const pose::ObjectFrame f = pose::object_frame(at, pose::object_centre(scene.model.positions));
      pose::Vector6d fd;
      for (int k = 0; k < 6; ++k) {
        const double h = 1e-3;
        pose::Vector6d e = pose::Vector6d::Zero();
        e[k] = h;
        const double up = scene.evaluate(cam, target, pose::apply_twist(at, f, e));
        const double down = scene.evaluate(cam, target, pose::apply_twist(at, f, -e));
        fd[k] = (up - down) / (2 * h);
      }
      const double cosine = g.dot(fd) / (g.norm() * fd.norm());
      EXPECT_GT(cosine, sh == 0 ? 0.995 : 0.98) << "gradient " << g.transpose() << "\nfinite differences " << fd.transpose();
      EXPECT_NEAR(g.norm() / fd.norm(), 1.0, sh == 0 ? 0.05 : 0.1);
    }
  }
}

// From views 10-25 deg away about random axes, with the centre off by up to 5 %, the
// refinement lands within 0.5 deg / 0.5 % of the view the target was rendered from.
TEST_F(Pose6, RecoversTheViewFromTensOfDegreesAway) {
  const Intrinsics cam = testkit::camera_for(96, 96);
  for (std::uint64_t seed : {1, 2, 3, 4}) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    Scene scene(ctx(), seed, 1);
    Rng rng = Rng::sequence(seed);
    const Pose truth = looking_at_origin({rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 1});
    const Image target = scene.view(cam, truth);
    const Eigen::Vector3d axis(rng.normal(), rng.normal(), rng.normal());
    const Eigen::Vector3d shift(rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03));
    const Pose start = orbit(truth, axis, rng.uniform(10, 25), shift);
    const pose::Refinement r = scene.refine(cam, target, {start});
    EXPECT_TRUE(r.improved);
    // The losses reported are those of the result and the start at the finest level (here
    // the camera's own size).
    EXPECT_NEAR(r.loss, scene.evaluate(cam, target, r.cam_from_world), 1e-9);
    EXPECT_NEAR(r.initial_loss, scene.evaluate(cam, target, start), 1e-9);
    EXPECT_LT(rotation_error_deg(r.cam_from_world, truth), 0.5) << "from " << rotation_error_deg(start, truth);
    EXPECT_LT(centre_error_pct(r.cam_from_world, truth), 0.5);
  }
}

// Several starts race at the coarsest level: a near one beats a wrong one listed first.
TEST_F(Pose6, TheBestOfSeveralStartsGoesOn) {
  const Intrinsics cam = testkit::camera_for(96, 96);
  Scene scene(ctx(), 5, 0);
  const Pose truth = looking_at_origin({0.1, -0.2, 1});
  const Image target = scene.view(cam, truth);
  const Pose wrong = orbit(truth, {0, 1, 0}, 120, {0, 0, 0});
  const Pose near = orbit(truth, {1, 0, 0}, 8, {0.01, 0, 0});
  const pose::Refinement r = scene.refine(cam, target, {wrong, near});
  EXPECT_EQ(r.start, 1u);
  EXPECT_TRUE(r.improved);
  EXPECT_LT(rotation_error_deg(r.cam_from_world, truth), 0.5);

  // Finalists go on through every level and the lowest at the finest wins, whatever the
  // race said: with no race steps the first start, the wrong one, wins the race, and only
  // a second finalist finds the near start's view.
  for (int finalists : {1, 2}) {
    SCOPED_TRACE(std::to_string(finalists) + " finalists");
    pose::RefineOptions o;
    o.start_iterations = 0;
    o.finalists = finalists;
    pose::PoseRefiner refiner(ctx(), scene.model, o);
    const pose::Refinement f = refiner.refine(scene.renderer, scene.device, cam, target, {wrong, near});
    if (finalists == 1) {
      EXPECT_GT(rotation_error_deg(f.cam_from_world, truth), 30.0);
    } else {
      EXPECT_EQ(f.start, 1u);
      EXPECT_LT(rotation_error_deg(f.cam_from_world, truth), 0.5);
    }
    // The near start listed first wins either way (not merely the last finalist).
    const pose::Refinement n = refiner.refine(scene.renderer, scene.device, cam, target, {near, wrong});
    EXPECT_EQ(n.start, 0u);
    EXPECT_LT(rotation_error_deg(n.cam_from_world, truth), 0.5);
  }
}

// Given more starts than race, one render each screens them: a near start listed last,
// behind far ones of every side, still goes on.
TEST_F(Pose6, ScreeningFindsTheNearStartAmongMany) {
  const Intrinsics cam = testkit::camera_for(96, 96);
  const pose::RefineOptions defaults;
  for (std::uint64_t seed : {7, 8}) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    Scene scene(ctx(), seed, 0);
    Rng rng = Rng::sequence(seed);
    const Pose truth = looking_at_origin({rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), 1});
    const Image target = scene.view(cam, truth);
    std::vector<Pose> starts;
    for (int i = 0; i < 3 * defaults.race; ++i)
      starts.push_back(orbit(truth, {rng.normal(), rng.normal(), rng.normal()}, rng.uniform(60, 170), {0, 0, 0}));
    starts.push_back(orbit(truth, {rng.normal(), rng.normal(), rng.normal()}, 10, {0.01, 0, 0}));
    const pose::Refinement r = scene.refine(cam, target, starts);
    EXPECT_EQ(r.start, starts.size() - 1);
    EXPECT_LT(rotation_error_deg(r.cam_from_world, truth), 0.5);
    // Only `race` starts descended (the screen's renders are not steps).
    const int levels = int(pose::pyramid_levels(cam, defaults).size());
    EXPECT_LE(r.iterations, defaults.race * defaults.start_iterations + levels * defaults.iterations);
  }
}

// A start already at the target's view has nothing to gain: the first start comes back.
TEST_F(Pose6, AnExactStartIsKept) {
  const Intrinsics cam = testkit::camera_for(64, 64);
  Scene scene(ctx(), 6, 0);
  const Pose truth = looking_at_origin({0, 0.2, 1});
  const Image target = scene.view(cam, truth);
  const pose::Refinement r = scene.refine(cam, target, {truth});
  EXPECT_LT(rotation_error_deg(r.cam_from_world, truth), 0.05);
  EXPECT_LT(centre_error_pct(r.cam_from_world, truth), 0.05);
  EXPECT_NEAR(r.initial_loss, scene.evaluate(cam, target, truth), 1e-9);
}

TEST(PoseRefinerLevels, HalveToTheCapThenDownToTheCoarsestSide) {
  const pose::RefineOptions o;  // max_side 200, coarse_side 40
  using Sizes = std::vector<std::pair<int, int>>;
  EXPECT_EQ(pose::pyramid_levels(testkit::camera_for(96, 96), o), (Sizes{{48, 48}, {96, 96}}));
  EXPECT_EQ(pose::pyramid_levels(testkit::camera_for(400, 300), o), (Sizes{{100, 75}, {200, 150}}));
  EXPECT_EQ(pose::pyramid_levels(testkit::camera_for(60, 45), o), (Sizes{{60, 45}}));
  EXPECT_EQ(pose::pyramid_levels(testkit::camera_for(1600, 1200), o), (Sizes{{100, 75}, {200, 150}}));
}

namespace {

// A camera `distance` from `centre` looking at it from `from`, turned by `roll` degrees
// about its axis.
Pose looking_at(const Eigen::Vector3d& centre, const Eigen::Vector3d& from, double distance, double roll) {
  Pose p = looking_at_origin(from);
  p.R = Eigen::AngleAxisd(roll * M_PI / 180, Eigen::Vector3d::UnitZ()).toRotationMatrix() * p.R;
  p.t = -p.R * (centre + distance * from.normalized());
  return p;
}

double degrees_between(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::clamp(a.normalized().dot(b.normalized()), -1.0, 1.0)) * 180 / M_PI;
}

// A rig of n views whose directions from `centre` stay within max_polar degrees of `axis`,
// at distances 3-4 and rolls within 10 degrees.
std::vector<Pose> rig(std::uint64_t seed, int n, const Eigen::Vector3d& centre, const Eigen::Vector3d& axis,
                      double max_polar) {
  Rng rng = Rng::sequence(seed);
  std::vector<Pose> out;
  while (int(out.size()) < n) {
    const Eigen::Vector3d d(rng.normal(), rng.normal(), rng.normal());
    if (degrees_between(d, axis) > max_polar) continue;
    out.push_back(looking_at(centre, d, rng.uniform(3, 4), rng.uniform(-10, 10)));
  }
  return out;
}

}  // namespace

// Full-sphere, hemisphere and one-sided rigs: every virtual view is a reference orbited
// about the centre (the centre where that reference sees it, at its distance), the views
// cover the rig's side densely and none lies far outside what the rig saw.
TEST(ViewBankPoses, OrbitTheReferencesOverWhatTheRigCovers) {
  const Eigen::Vector3d centre(0.2, -0.1, 0.3);
  const pose::ViewBankOptions options;
  struct Case {
    const char* name;
    Eigen::Vector3d axis;
    double max_polar;
  };
  for (const Case& c : {Case{"sphere", {0, 0, 1}, 180}, Case{"hemisphere", {0, 0, 1}, 90}, Case{"one side", {1, 0, 0}, 45}}) {
    for (std::uint64_t seed : {1, 2}) {
      SCOPED_TRACE(std::string(c.name) + ", seed " + std::to_string(seed));
      const std::vector<Pose> refs = rig(seed, 40, centre, c.axis, c.max_polar);
      const std::vector<Pose> views = pose::virtual_view_poses(refs, centre, options);
      ASSERT_FALSE(views.empty());
      for (const Pose& v : views) {
        // Some reference sees the centre at the same camera coordinates, and the view turns
        // from it by no more than the angle between their directions (its roll kept).
        double best = 1e9;
        const Pose* from = nullptr;
        for (const Pose& r : refs)
          if (const double d = ((v.R * centre + v.t) - (r.R * centre + r.t)).norm(); d < best) best = d, from = &r;
        EXPECT_LT(best, 1e-9);
        EXPECT_NEAR(rotation_error_deg(v, *from), degrees_between(v.center() - centre, from->center() - centre), 1e-6);
        EXPECT_NEAR(v.R.determinant(), 1.0, 1e-9);
        EXPECT_LT(degrees_between(v.center() - centre, c.axis), c.max_polar + 45) << "a view far outside the rig";
      }
      // Directions inside the rig's span have a virtual view within the spacing.
      Rng rng = Rng::sequence(100 + seed);
      int probes = 0;
      while (probes < 200) {
        const Eigen::Vector3d d(rng.normal(), rng.normal(), rng.normal());
        if (degrees_between(d, c.axis) > c.max_polar - 15) continue;
        ++probes;
        double nearest = 180;
        for (const Pose& v : views) nearest = std::min(nearest, degrees_between(v.center() - centre, d));
        EXPECT_LT(nearest, options.spacing_deg);
      }
    }
  }
}

// One reference, or several from one direction: views around it, none behind the part.
TEST(ViewBankPoses, ASingleDirectionGetsViewsAroundItNotBehind) {
  const Eigen::Vector3d centre = Eigen::Vector3d::Zero();
  const Pose one = looking_at(centre, {0.2, 0.3, 1}, 3.5, 4);
  for (const std::vector<Pose>& refs : {std::vector<Pose>{one}, std::vector<Pose>{one, one, one}}) {
    const std::vector<Pose> views = pose::virtual_view_poses(refs, centre);
    EXPECT_GT(views.size(), 1u);
    for (const Pose& v : views) EXPECT_LE(degrees_between(v.center(), one.center()), 90.0 + 1e-9);
  }
}

// The bank ranks a query by its render: a query seen from one of its views comes back as
// that view, and one seen between views as a view a few degrees away.
TEST_F(Pose6, ViewBankFindsTheViewAQueryWasSeenFrom) {
  const Intrinsics cam = testkit::camera_for(96, 96);
  Scene scene(ctx(), 9, 0);
  pose::ViewBankOptions options;
  options.spacing_deg = 12;
  const std::vector<Pose> refs = rig(3, 16, Eigen::Vector3d::Zero(), {0, 0, 1}, 50);
  const std::pair<int, int> size{48, 48};
  const pose::ViewBank bank(scene.renderer, scene.device, cam, size, refs, Eigen::Vector3d::Zero(), options);
  const std::vector<Pose> poses = pose::virtual_view_poses(refs, Eigen::Vector3d::Zero(), options);
  ASSERT_EQ(bank.size(), poses.size());
  const Intrinsics small = cam.scaled_to(size.first, size.second);
  for (std::size_t i : {std::size_t(0), poses.size() / 2, poses.size() - 1}) {
    const std::vector<Pose> top = bank.nearest(scene.view(small, poses[i]), 3);
    ASSERT_EQ(top.size(), 3u);
    EXPECT_LT(rotation_error_deg(top[0], poses[i]), 1e-9) << "view " << i;
  }
  Rng rng = Rng::sequence(4);
  for (int q = 0; q < 4; ++q) {
    const Pose truth = looking_at(Eigen::Vector3d::Zero(), {rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 1},
                                  rng.uniform(3.2, 3.8), rng.uniform(-5, 5));
    const std::vector<Pose> top = bank.nearest(scene.view(cam, truth), 1);
    EXPECT_LT(rotation_error_deg(top[0], truth), 2 * options.spacing_deg) << "query " << q;
  }
}

// A bank written out and read back ranks queries exactly as the one rendered; bytes that
// are not a whole, intact bank made under the same key and sizes are refused, with the
// reason.
TEST_F(Pose6, ViewBankReadsBackOnlyAWholeBankOfItsKey) {
  const Intrinsics cam = testkit::camera_for(96, 96);
  Scene scene(ctx(), 9, 0);
  pose::ViewBankOptions options;
  options.spacing_deg = 20;
  const std::vector<Pose> refs = rig(3, 16, Eigen::Vector3d::Zero(), {0, 0, 1}, 50);
  const std::pair<int, int> size{48, 48};
  const pose::ViewBank bank(scene.renderer, scene.device, cam, size, refs, Eigen::Vector3d::Zero(), options);
  const std::string bytes = bank.to_bytes("key A");
  std::string why;
  const std::optional<pose::ViewBank> back = pose::ViewBank::from_bytes(bytes, "key A", size, options, why);
  ASSERT_TRUE(back) << why;
  ASSERT_EQ(back->size(), bank.size());
  Rng rng = Rng::sequence(5);
  for (int q = 0; q < 3; ++q) {
    const Pose truth = looking_at(Eigen::Vector3d::Zero(), {rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), 1},
                                  rng.uniform(3.2, 3.8), rng.uniform(-5, 5));
    const Image query = scene.view(cam, truth);
    const std::vector<Pose> a = bank.nearest(query, 4), b = back->nearest(query, 4);
    ASSERT_EQ(a.size(), b.size());
    for (std::size_t k = 0; k < a.size(); ++k) {
      EXPECT_EQ(a[k].R, b[k].R) << "query " << q << " rank " << k;
      EXPECT_EQ(a[k].t, b[k].t) << "query " << q << " rank " << k;
    }
  }
  auto refused = [&](const std::string& bad, std::string_view key, std::string_view reason,
                     std::pair<int, int> at = {48, 48}) {
    std::string said;
    EXPECT_FALSE(pose::ViewBank::from_bytes(bad, key, at, options, said)) << reason;
    EXPECT_NE(said.find(reason), std::string::npos) << said << ", not " << reason;
  };
  refused(bytes, "key B", "another model");
  refused(bytes, "key A", "another render", {64, 48});
  refused(bytes.substr(0, bytes.size() - 1), "key A", "damaged");
  refused(bytes.substr(0, 30), "key A", "truncated");  // shorter than the magic and the checksum
  refused(bytes + "x", "key A", "damaged");
  std::string flipped = bytes;
  flipped[flipped.size() / 2] ^= 1;
  refused(flipped, "key A", "damaged");
  refused("x" + bytes.substr(1), "key A", "not a view bank");
  refused("", "key A", "not a view bank");
  // Damage the checksum does not see (resealed): each field is still checked.
  const std::size_t fields = bytes.find("key A") + 5;  // view count, render w/h, thumbnail w/h, then poses
  auto resealed = [](std::string b) {
    const std::uint64_t sum = hash64(std::string_view(b).substr(0, b.size() - 8));
    std::memcpy(b.data() + b.size() - 8, &sum, 8);
    return b;
  };
  auto with_int = [&](std::size_t at, std::int32_t v) {
    std::string b = bytes;
    std::memcpy(b.data() + at, &v, 4);
    return resealed(b);
  };
  refused(with_int(fields - 9, -1), "key A", "truncated");                 // the key's length
  refused(with_int(fields - 9, 1 << 30), "key A", "truncated");
  refused(resealed(bytes.substr(0, fields + 8) + std::string(8, '\0')), "key A", "truncated");  // in the sizes
  refused(resealed(bytes.substr(0, bytes.size() - 8) + "x" + std::string(8, '\0')), "key A", "trailing bytes");
  refused(with_int(fields, 0), "key A", "impossible number of views");
  refused(with_int(fields, 1 << 21), "key A", "impossible number of views");
  refused(with_int(fields + 4, 4096), "key A", "another render");
  refused(with_int(fields + 12, 7), "key A", "another render or thumbnail size");
  refused(with_int(fields, std::int32_t(bank.size() + 1)), "key A", "truncated");
  std::string not_rigid = bytes;  // the first pose's R(0, 0)
  const double two = 2.0;
  std::memcpy(not_rigid.data() + fields + 20, &two, sizeof two);
  refused(resealed(not_rigid), "key A", "not a rigid motion");
  std::string mirrored = bytes;  // the first pose's R negated: orthogonal, determinant -1
  for (int k = 0; k < 9; ++k) {
    double v;
    std::memcpy(&v, mirrored.data() + fields + 20 + 8 * k, 8);
    v = -v;
    std::memcpy(mirrored.data() + fields + 20 + 8 * k, &v, 8);
  }
  refused(resealed(mirrored), "key A", "not a rigid motion");
  std::string infinite = bytes;  // the first pose's t.x
  const double inf = std::numeric_limits<double>::infinity();
  std::memcpy(infinite.data() + fields + 20 + 72, &inf, sizeof inf);
  refused(resealed(infinite), "key A", "not a rigid motion");
  std::string nan = bytes;  // the last thumbnail's last value
  const float not_a_number = std::nanf("");
  std::memcpy(nan.data() + nan.size() - 8 - sizeof(float), &not_a_number, sizeof(float));
  refused(resealed(nan), "key A", "not finite");
}
