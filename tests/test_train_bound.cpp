// The part's bound from the reference cameras: where they look and what their frames hold,
// for rigs that surround the part and for rigs that do not.
#include <cmath>
#include <random>

#include "engine/core/error.hpp"
#include "engine/train/object_bound.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;
using namespace splatpose::train;

namespace {

constexpr double kDeg = M_PI / 180;

// OpenCV world-to-camera pose at `centre` looking at `target` (world z up).
Pose looking_at(const Eigen::Vector3d& centre, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - centre).normalized();
  const Eigen::Vector3d up = std::abs(z.z()) > 0.99 ? Eigen::Vector3d::UnitX() : Eigen::Vector3d::UnitZ();
  const Eigen::Vector3d x = z.cross(up).normalized(), y = z.cross(x);
  Pose p;
  p.R.row(0) = x.transpose();
  p.R.row(1) = y.transpose();
  p.R.row(2) = z.transpose();
  p.t = -p.R * centre;
  return p;
}

// MAD-Sim's camera: 39.6 degrees across, 200 px.
Intrinsics camera() { return Intrinsics::from_fov_x(2 * std::atan(400.0 / 1111.111), 200, 200); }

// Cameras at `distance` from `part`, at polar angles [polar0, polar1] (from +z) and azimuths
// [az0, az1], degrees, on a grid.
std::vector<BoundCamera> rig(const Eigen::Vector3d& part, double distance, double polar0, double polar1, double az0,
                             double az1) {
  std::vector<BoundCamera> out;
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j < 10; ++j) {
      const double polar = (polar0 + (polar1 - polar0) * i / 5) * kDeg, az = (az0 + (az1 - az0) * j / 9.0) * kDeg;
      const Eigen::Vector3d c =
          part + distance * Eigen::Vector3d(std::sin(polar) * std::cos(az), std::sin(polar) * std::sin(az), std::cos(polar));
      out.push_back({looking_at(c, part), camera()});
    }
  return out;
}

struct Rig {
  const char* name;
  std::vector<BoundCamera> cameras;
  // The direction a one-sided rig looks along (zero for the others): far behind the part
  // along it is the background the cameras see past the part, not a stray point.
  Eigen::Vector3d looks_along = Eigen::Vector3d::Zero();
};

// A part of radius 0.8 at (0.3, -0.2, 0.5) seen from 4 units: the whole sphere, the upper
// hemisphere only (a turntable from above), and one side (a fixed arc of cameras).
const Eigen::Vector3d kPart(0.3, -0.2, 0.5);
std::vector<Rig> rigs() {
  return {{"full sphere", rig(kPart, 4, 5, 175, 0, 324)},
          {"upper hemisphere", rig(kPart, 4, 10, 80, 0, 324)},
          {"one side", rig(kPart, 4, 60, 100, -40, 40), -Eigen::Vector3d::UnitX()}};
}

std::vector<Eigen::Vector3f> ball(const Eigen::Vector3d& centre, double radius, int count, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::vector<Eigen::Vector3f> out;
  while (int(out.size()) < count) {
    const Eigen::Vector3d d(u(rng), u(rng), u(rng));
    if (d.norm() <= 1) out.push_back((centre + radius * d).cast<float>());
  }
  return out;
}

TEST(TrainBound, EveryRigLooksAtThePart) {
  // The sphere a 39.6-degree frame holds at 4 units: 4 sin(19.8 deg).
  const double framed = 4 * std::sin(std::atan(400.0 / 1111.111));
  for (const Rig& r : rigs()) {
    const ObjectBound b = bound_object(r.cameras);
    EXPECT_LT((b.center - kPart).norm(), 1e-9) << r.name;
    EXPECT_NEAR(b.radius, framed, 1e-9) << r.name;
  }
}

TEST(TrainBound, PartPointsAreKeptAndStrayPointsDropped) {
  for (const Rig& r : rigs())
    for (unsigned seed : {1u, 2u, 3u}) {
      const std::vector<Eigen::Vector3f> part = ball(kPart, 0.8, 300, seed);
      EXPECT_EQ(points_framed_by_most(r.cameras, part).size(), part.size()) << r.name << ", seed " << seed;
      // Mis-triangulated points far from the part, in every direction (beside the part for
      // the one-sided rig): most frames miss them.
      std::vector<Eigen::Vector3f> stray;
      for (const Eigen::Vector3f& p : ball(Eigen::Vector3d::Zero(), 1, 300, seed + 10)) {
        const Eigen::Vector3d d = p.cast<double>() - p.cast<double>().dot(r.looks_along) * r.looks_along;
        stray.push_back((kPart + 3.5 * d.normalized()).cast<float>());
      }
      EXPECT_LT(points_framed_by_most(r.cameras, stray).size(), stray.size() / 10) << r.name << ", seed " << seed;
    }
}

TEST(TrainBound, RadiusIsTheMedianFrameAndPointsNeedHalfTheFrames) {
  // Cameras at 3, 3, 4, 6 and 8 units, 12 of each: the median frame holds 4 sin(19.8 deg),
  // which neither the mean (4.8), the nearest (3) nor the farthest (8) camera gives.
  std::vector<BoundCamera> cameras = rig(kPart, 1, 20, 160, 0, 324);
  const double distances[5] = {3, 3, 4, 6, 8};
  for (std::size_t i = 0; i < cameras.size(); ++i) {
    const Eigen::Vector3d dir = (cameras[i].cam_from_world.center() - kPart).normalized();
    cameras[i].cam_from_world = looking_at(kPart + distances[i % 5] * dir, kPart);
  }
  const ObjectBound b = bound_object(cameras);
  EXPECT_LT((b.center - kPart).norm(), 1e-9);
  EXPECT_NEAR(b.radius, 4 * std::sin(std::atan(400.0 / 1111.111)), 1e-9);

  // Four cameras look at A, six at B, 20 units apart: A is in 40 % of the frames (dropped),
  // B in 60 % (kept).
  const Eigen::Vector3d a(-10, 0, 0), bb(10, 0, 0);
  std::vector<BoundCamera> split;
  for (int i = 0; i < 4; ++i) split.push_back({looking_at(a + Eigen::Vector3d(0, -4, 0.5 * i), a), camera()});
  for (int i = 0; i < 6; ++i) split.push_back({looking_at(bb + Eigen::Vector3d(0, -4, 0.5 * i), bb), camera()});
  const std::vector<std::size_t> kept = points_framed_by_most(split, {a.cast<float>(), bb.cast<float>()});
  EXPECT_EQ(kept, (std::vector<std::size_t>{1}));
}

TEST(TrainBound, ParallelCamerasTakeTheCentreFromThePoints) {
  // A row of cameras all facing +y (a conveyor seen from one side): the axes never cross.
  std::vector<BoundCamera> cameras;
  for (int i = 0; i < 8; ++i) {
    const Eigen::Vector3d c(-1.0 + 0.25 * i, -4, 0.5);
    cameras.push_back({looking_at(c, c + Eigen::Vector3d::UnitY()), camera()});
  }
  EXPECT_THROW(bound_object(cameras), Error);
  const std::vector<Eigen::Vector3f> points = ball(Eigen::Vector3d(0, 0, 0.5), 0.5, 500, 4);
  const ObjectBound b = bound_object(cameras, points);
  EXPECT_LT((b.center - Eigen::Vector3d(0, 0, 0.5)).norm(), 0.1);
  EXPECT_GT(b.radius, 0.5);
  EXPECT_EQ(points_framed_by_most(cameras, points).size(), points.size());
}

TEST(TrainBound, CamerasLookingAwayAreRefused) {
  // Every camera faces away from the point its axes (extended backwards) meet.
  std::vector<BoundCamera> cameras;
  for (const BoundCamera& c : rig(Eigen::Vector3d::Zero(), 4, 30, 60, 0, 300)) {
    const Eigen::Vector3d centre = c.cam_from_world.center();
    cameras.push_back({looking_at(centre, 2 * centre), camera()});
  }
  EXPECT_THROW(bound_object(cameras), Error);
}

}  // namespace
