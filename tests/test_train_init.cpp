// Initial models (point cloud, random ball), the scene extent and the reference subset.
#include <cmath>
#include <random>
#include <set>

#include "engine/core/error.hpp"
#include "testkit/testkit.hpp"
#include "engine/train/trainer.hpp"

using namespace splatpose;
using namespace splatpose::train;

namespace {

TEST(TrainInit, FromPointsFollows3dgs) {
  // A 5x5x5 grid of spacing 0.1: interior points have 6 neighbours at 0.1, so the three
  // nearest are all at 0.1 and the scale is 0.1.
  std::vector<Eigen::Vector3f> xyz, rgb;
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j)
      for (int k = 0; k < 5; ++k) {
        xyz.emplace_back(0.1f * i, 0.1f * j, 0.1f * k);
        rgb.emplace_back(0.1f * i, 0.5f, 1.0f);
      }
  const splat::GaussianModel m = init_from_points(xyz, rgb);
  ASSERT_EQ(m.size(), 125u);
  EXPECT_EQ(m.sh_degree, 0);
  EXPECT_NO_THROW(m.validate());
  const double C0 = 0.28209479177387814;
  for (std::size_t g = 0; g < m.size(); ++g) {
    for (int c = 0; c < 3; ++c) {
      EXPECT_EQ(m.positions[3 * g + c], xyz[g][c]);
      EXPECT_NEAR(m.log_scales[3 * g + c], std::log(0.1), 1e-5);
      EXPECT_NEAR(m.sh_dc[3 * g + c], (rgb[g][c] - 0.5) / C0, 1e-5);
    }
    EXPECT_NEAR(1 / (1 + std::exp(-m.opacity_logits[g])), 0.1, 1e-6);
    EXPECT_EQ(m.rotations[4 * g], 1.0f);
    EXPECT_EQ(m.rotations[4 * g + 1], 0.0f);
    for (int k = 0; k < 45; ++k) ASSERT_EQ(m.sh_rest[g * 45 + k], 0.0f);
  }
}

TEST(TrainInit, NearestNeighboursMatchBruteForce) {
  std::mt19937_64 rng(5);
  std::normal_distribution<float> d(0, 1);
  std::vector<Eigen::Vector3f> xyz, rgb;
  for (int i = 0; i < 1500; ++i) {
    // Clustered and spread points, one far outlier, one duplicate.
    const float s = i % 3 == 0 ? 0.01f : 1.0f;
    xyz.emplace_back(s * d(rng), s * d(rng), 0.3f * s * d(rng));
    rgb.emplace_back(0.5f, 0.5f, 0.5f);
  }
  xyz.emplace_back(50, 50, 50);
  rgb.emplace_back(0.5f, 0.5f, 0.5f);
  xyz.push_back(xyz[7]);
  rgb.emplace_back(0.5f, 0.5f, 0.5f);
  const splat::GaussianModel m = init_from_points(xyz, rgb);
  for (std::size_t i = 0; i < xyz.size(); ++i) {
    std::vector<double> d2;
    for (std::size_t j = 0; j < xyz.size(); ++j)
      if (j != i) d2.push_back((xyz[i].cast<double>() - xyz[j].cast<double>()).squaredNorm());
    std::partial_sort(d2.begin(), d2.begin() + 3, d2.end());
    const double mean = std::max((d2[0] + d2[1] + d2[2]) / 3, 1e-7);
    ASSERT_NEAR(m.log_scales[3 * i], std::log(std::sqrt(mean)), 1e-5) << "point " << i;
  }
}

TEST(TrainInit, TinyCloudsAndBadInput) {
  const splat::GaussianModel one = init_from_points({Eigen::Vector3f(1, 2, 3)}, {Eigen::Vector3f(1, 1, 1)});
  EXPECT_NEAR(one.log_scales[0], std::log(std::sqrt(1e-7)), 1e-6);  // no neighbours: the 3DGS floor
  const splat::GaussianModel two = init_from_points({Eigen::Vector3f(0, 0, 0), Eigen::Vector3f(0, 0, 2)},
                                                    {Eigen::Vector3f(1, 1, 1), Eigen::Vector3f(0, 0, 0)});
  EXPECT_NEAR(two.log_scales[0], std::log(2.0), 1e-6);
  EXPECT_THROW(init_from_points({}, {}), Error);
  EXPECT_THROW(init_from_points({Eigen::Vector3f(0, 0, 0)}, {}), Error);
  EXPECT_THROW(init_from_points({Eigen::Vector3f(NAN, 0, 0)}, {Eigen::Vector3f(0, 0, 0)}), Error);
}

TEST(TrainInit, RandomBallIsDeterministicAndInside) {
  const Eigen::Vector3f center(1, -2, 0.5f);
  const splat::GaussianModel a = init_random(center, 2.0f, 3000, 9), b = init_random(center, 2.0f, 3000, 9);
  const splat::GaussianModel c = init_random(center, 2.0f, 3000, 10);
  ASSERT_EQ(a.size(), 3000u);
  EXPECT_EQ(a.positions, b.positions);
  EXPECT_NE(a.positions, c.positions);
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  int outer = 0;
  for (std::size_t g = 0; g < a.size(); ++g) {
    const Eigen::Vector3f p(a.positions[3 * g], a.positions[3 * g + 1], a.positions[3 * g + 2]);
    ASSERT_LE((p - center).norm(), 2.0f + 1e-5f);
    mean += p.cast<double>();
    outer += (p - center).norm() > 2.0f * std::cbrt(0.5f);  // half the volume lies outside this radius
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(a.sh_dc[3 * g + k], 0.5 / 255, 0.5 / 255 + 1e-6);
  }
  EXPECT_NEAR(outer / 3000.0, 0.5, 0.05);
  EXPECT_LT((mean / 3000.0 - center.cast<double>()).norm(), 0.1);
  EXPECT_THROW(init_random(center, 0, 10, 1), Error);
  EXPECT_THROW(init_random(center, 1, 0, 1), Error);
}

TEST(TrainInit, SceneExtentIs1point1TimesTheLargestDistance) {
  std::vector<TrainingView> views(3);
  const Eigen::Vector3d centers[3] = {{0, 0, 4}, {0, 0, -4}, {0, 3, 0}};  // mean (0, 1, 0)
  for (int i = 0; i < 3; ++i) views[i].cam_from_world.t = -centers[i];     // R = I: centre = -t
  EXPECT_NEAR(scene_extent(views), 1.1 * std::sqrt(17.0), 1e-5);
  views.resize(1);
  EXPECT_EQ(scene_extent(views), 1.0f);
  EXPECT_THROW(scene_extent({}), Error);
}

TEST(TrainInit, ReferenceSubsetIsRepeatableSortedAndDistinct) {
  const std::vector<int> a = choose_reference_subset(210, 0.25, 3), b = choose_reference_subset(210, 0.25, 3);
  EXPECT_EQ(a, b);
  EXPECT_EQ(a.size(), 53u);  // round(52.5)
  EXPECT_TRUE(std::is_sorted(a.begin(), a.end()));
  EXPECT_EQ(std::set<int>(a.begin(), a.end()).size(), a.size());
  EXPECT_GE(a.front(), 0);
  EXPECT_LT(a.back(), 210);
  EXPECT_NE(a, choose_reference_subset(210, 0.25, 4));
  EXPECT_EQ(choose_reference_subset(10, 0.01, 1).size(), 1u);  // at least one
  const std::vector<int> all = choose_reference_subset(7, 1.0, 1);
  EXPECT_EQ(all, (std::vector<int>{0, 1, 2, 3, 4, 5, 6}));
  EXPECT_THROW(choose_reference_subset(10, 0.0, 1), Error);
  EXPECT_THROW(choose_reference_subset(10, 1.5, 1), Error);
  EXPECT_THROW(choose_reference_subset(0, 0.5, 1), Error);
}

}  // namespace
