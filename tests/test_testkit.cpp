// The test helpers that other tests use as their judge (testing/testing.hpp): checked
// against hand-computed values, so a wrong helper cannot make those tests pass.
#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>
#include <vector>

#include "testkit/orbit_views.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;

namespace {

class Testkit : public testkit::DeviceTest {};

TEST(TestkitPsnr, MatchesHandComputedValues) {
  const std::vector<float> zeros(12, 0.0f), tenths(12, 0.1f);
  EXPECT_DOUBLE_EQ(testkit::psnr(zeros, zeros), 200.0);
  EXPECT_NEAR(testkit::psnr(zeros, tenths), 20.0, 1e-5);  // MSE 0.01
  std::vector<float> one_off = zeros;
  one_off[0] = 1.0f;  // MSE 1/12
  EXPECT_NEAR(testkit::psnr(one_off, zeros), 10 * std::log10(12.0), 1e-9);
  EXPECT_THROW(testkit::psnr(zeros, std::vector<float>(11, 0.0f)), std::invalid_argument);
}

TEST_F(Testkit, OrbitViewsLookAtTheOriginFromThreeUnits) {
  splat::GaussianModel one;
  one.resize(1);
  one.opacity_logits[0] = 3.0f;
  one.rotations[0] = 1;
  for (float& s : one.log_scales) s = std::log(0.2f);
  const std::vector<train::TrainingView> views = testkit::orbit_views(ctx(), one, 4, 16);
  ASSERT_EQ(views.size(), 4u);
  for (const train::TrainingView& v : views) {
    EXPECT_NEAR(v.cam_from_world.center().norm(), 3.0, 1e-9) << v.name;
    const Eigen::Vector3d origin = v.cam_from_world.R * Eigen::Vector3d::Zero() + v.cam_from_world.t;
    EXPECT_NEAR(origin.x(), 0, 1e-9) << v.name;
    EXPECT_NEAR(origin.y(), 0, 1e-9) << v.name;
    EXPECT_NEAR(origin.z(), 3.0, 1e-9) << v.name;  // in front of the camera
    ASSERT_EQ(v.rgb.width, 16);
    ASSERT_EQ(v.rgb.height, 16);
    // The Gaussian at the origin darkens the centre against the white background.
    EXPECT_LT(v.rgb.at(8, 8, 0), 0.9f) << v.name;
  }
}

}  // namespace
