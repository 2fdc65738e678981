// The float64 reference rasteriser on hand-computed cases, its projection against
// independent computations (pinhole projection, autodiff Jacobian, eigen-decomposition),
// invariances (index order, rigid motion of scene and camera), and its speed.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <tuple>
#include <numbers>
#include <vector>

#include <Eigen/Eigenvalues>
#include <unsupported/Eigen/AutoDiff>

#include "engine/core/error.hpp"
#include "engine/splat/reference_rasterizer.hpp"

using namespace splatpose;
using namespace splatpose::splat;

namespace {

constexpr double kC0 = 0.28209479177387814;

// 37x29 (not multiples of 16) with the principal point centred: the optical axis lands
// on pixel (18, 14) exactly.
Intrinsics camera(int w = 37, int h = 29, double f = 50) {
  Intrinsics k;
  k.width = w;
  k.height = h;
  k.fx = k.fy = f;
  k.cx = w / 2.0;
  k.cy = h / 2.0;
  return k;
}

double sigmoid(float logit) { return 1.0 / (1.0 + std::exp(-static_cast<double>(logit))); }
float logit(double p) { return static_cast<float>(std::log(p / (1 - p))); }

// Appends an axis-aligned Gaussian with SH degree 0.
void add(GaussianModel& m, Eigen::Vector3d p, double scale, double opacity, Eigen::Vector3d dc) {
  const std::size_t g = m.size();
  m.positions.insert(m.positions.end(), {float(p.x()), float(p.y()), float(p.z())});
  const float ls = static_cast<float>(std::log(scale));
  m.log_scales.insert(m.log_scales.end(), {ls, ls, ls});
  m.rotations.insert(m.rotations.end(), {1, 0, 0, 0});
  m.opacity_logits.push_back(logit(opacity));
  m.sh_dc.insert(m.sh_dc.end(), {float(dc.x()), float(dc.y()), float(dc.z())});
  m.sh_rest.resize((g + 1) * kShRestPerGaussian, 0.0f);
}

// DC value that gives colour c (before clamping) for degree 0.
double dc_for(double c) { return (c - 0.5) / kC0; }

Eigen::Vector3d pixel(const Image& im, int i, int j) { return {im.at(i, j, 0), im.at(i, j, 1), im.at(i, j, 2)}; }

Pose look_at(const Eigen::Vector3d& eye, const Eigen::Vector3d& target) {
  const Eigen::Vector3d z = (target - eye).normalized();
  const Eigen::Vector3d x = z.cross(Eigen::Vector3d(0, -1, 0)).normalized();  // y down
  const Eigen::Vector3d y = z.cross(x);
  Pose p;
  p.R.row(0) = x;
  p.R.row(1) = y;
  p.R.row(2) = z;
  p.t = -p.R * eye;
  return p;
}

bool images_equal(const Image& a, const Image& b) { return a.width == b.width && a.pixels == b.pixels; }

}  // namespace

TEST(SplatReference, SingleIsotropicGaussianMatchesTheClosedForm) {
  const Intrinsics k = camera();
  GaussianModel m;
  const double z = 2.0, s = 0.04, op = 0.8;
  add(m, {0, 0, z}, s, op, {dc_for(0.9), dc_for(0.2), dc_for(0.6)});
  const RenderResult r = render_reference(m, k, Pose{});
  ASSERT_EQ(r.rgb.width, 37);
  ASSERT_EQ(r.rgb.height, 29);
  ASSERT_EQ(r.rgb.channels, 3);
  ASSERT_EQ(r.alpha.channels, 1);
  ASSERT_EQ(r.depth.channels, 1);

  const double sf = std::exp(static_cast<double>(m.log_scales[0]));
  const double var = std::pow(k.fx * sf / z, 2) + 0.3;
  const double a = sigmoid(m.opacity_logits[0]);
  const Eigen::Vector3d colour(kC0 * m.sh_dc[0] + 0.5, kC0 * m.sh_dc[1] + 0.5, kC0 * m.sh_dc[2] + 0.5);
  for (auto [di, dj] : {std::pair{0, 0}, {2, 1}, {-1, -3}, {3, 0}}) {
    const int i = 18 + di, j = 14 + dj;
    const double alpha = a * std::exp(-0.5 * (di * di + dj * dj) / var);
    const Eigen::Vector3d expected = colour * alpha + Eigen::Vector3d::Ones() * (1 - alpha);
    for (int c = 0; c < 3; ++c) EXPECT_NEAR(r.rgb.at(i, j, c), expected[c], 1e-6) << i << "," << j;
    EXPECT_NEAR(r.alpha.at(i, j, 0), alpha, 1e-6);
    EXPECT_NEAR(r.depth.at(i, j, 0), z * alpha, 1e-6);
  }
  EXPECT_NEAR(r.rgb.at(18, 14, 0), 0.9 * op + (1 - op), 1e-6);

  const ProjectedGaussian p = project_reference(m, 0, k, Pose{});
  EXPECT_TRUE(p.visible);
  EXPECT_EQ(p.mean2d, Eigen::Vector2d(18, 14));
  EXPECT_NEAR(p.cov2d[0], var, 1e-12);
  EXPECT_NEAR(p.cov2d[1], 0, 1e-15);
  EXPECT_NEAR(p.conic[0], 1 / var, 1e-12);
  // mid^2 - det = 0 < 0.1: lambda_max = var + sqrt(0.1).
  EXPECT_EQ(p.radius, static_cast<int>(std::ceil(3 * std::sqrt(var + std::sqrt(0.1)))));
  EXPECT_EQ(p.depth, z);
  EXPECT_NEAR(p.opacity, op, 1e-7);
}

TEST(SplatReference, ShDegreeZeroColourIsC0TimesDcPlusHalfClampedBelowOnly) {
  const Intrinsics k = camera();
  GaussianModel m;
  add(m, {0, 0, 2}, 0.05, 0.5, {-3.0, 0.0, 4.0});  // below 0, exactly 0.5, above 1
  const ProjectedGaussian p = project_reference(m, 0, k, Pose{});
  EXPECT_EQ(p.colour[0], 0.0);
  EXPECT_DOUBLE_EQ(p.colour[1], 0.5);
  EXPECT_DOUBLE_EQ(p.colour[2], kC0 * 4.0 + 0.5);
  EXPECT_GT(p.colour[2], 1.0);
  const RenderResult r = render_reference(m, k, Pose{});
  const double a = sigmoid(m.opacity_logits[0]);
  EXPECT_NEAR(r.rgb.at(18, 14, 0), 1 - a, 1e-6);
  EXPECT_NEAR(r.rgb.at(18, 14, 2), p.colour[2] * a + (1 - a), 1e-6);
}

TEST(SplatReference, ShBasisIsOrthonormalAndFollowsThe3DGSOrder) {
  // With one coefficient k set to 1, eval_sh gives the basis function Y_k(dir); over a
  // Fibonacci sphere, sum Y_k Y_l * 4 pi / n ~ delta_kl checks every constant and that
  // no two coefficients share a function.
  GaussianModel m;
  m.sh_degree = 3;
  m.resize(16);
  for (int k = 1; k <= 15; ++k) m.rest(k, 0, k) = 1.0f;
  m.sh_dc[0] = 1.0f;  // Gaussian 0: the DC function
  const int n = 20000;
  std::vector<std::vector<double>> values(16, std::vector<double>(n));
  for (int s = 0; s < n; ++s) {
    const double zc = 1 - (2.0 * s + 1) / n, r = std::sqrt(1 - zc * zc), phi = s * std::numbers::pi * (3 - std::sqrt(5.0));
    const Eigen::Vector3d dir(r * std::cos(phi), r * std::sin(phi), zc);
    for (int k = 0; k < 16; ++k) values[k][s] = eval_sh_reference(m, k, dir)[0];
  }
  for (int a = 0; a < 16; ++a)
    for (int b = 0; b < 16; ++b) {
      double dot = 0;
      for (int s = 0; s < n; ++s) dot += values[a][s] * values[b][s];
      EXPECT_NEAR(dot * 4 * std::numbers::pi / n, a == b ? 1.0 : 0.0, 2e-3) << a << " " << b;
    }
  // Order and signs of 3DGS computeColorFromSH at a few directions.
  const Eigen::Vector3d y(0, 1, 0), zdir(0, 0, 1), x(1, 0, 0);
  EXPECT_DOUBLE_EQ(eval_sh_reference(m, 1, y)[0], -0.4886025119029199);
  EXPECT_DOUBLE_EQ(eval_sh_reference(m, 2, zdir)[0], 0.4886025119029199);
  EXPECT_DOUBLE_EQ(eval_sh_reference(m, 3, x)[0], -0.4886025119029199);
  EXPECT_DOUBLE_EQ(eval_sh_reference(m, 6, zdir)[0], 2 * 0.31539156525252005);
  EXPECT_DOUBLE_EQ(eval_sh_reference(m, 8, x)[0], 0.5462742152960396);
  EXPECT_DOUBLE_EQ(eval_sh_reference(m, 12, zdir)[0], 2 * 0.3731763325901154);
  EXPECT_DOUBLE_EQ(eval_sh_reference(m, 15, x)[0], -0.5900435899266435);
  EXPECT_DOUBLE_EQ(eval_sh_reference(m, 9, y)[0], 0.5900435899266435);
  // Degree limits what is used: at degree 1 the k >= 4 coefficients are ignored.
  m.sh_degree = 1;
  EXPECT_EQ(eval_sh_reference(m, 6, zdir)[0], 0.0);
}

TEST(SplatReference, ColourDirectionIsFromTheCameraCentreInWorld) {
  // Degree 1, coefficient k=2 (C1 * dir.z) only: seen from a camera on the -z side the
  // direction is +z; moving the camera to the +x side makes it -x.
  GaussianModel m;
  add(m, {0, 0, 0}, 0.05, 0.5, {0, 0, 0});
  m.sh_degree = 1;
  m.rest(0, 0, 2) = 1.0f;
  m.rest(0, 1, 3) = 1.0f;  // green: -C1 * dir.x
  const Intrinsics k = camera();
  const ProjectedGaussian front = project_reference(m, 0, k, look_at({0, 0, -3}, {0, 0, 0}));
  EXPECT_NEAR(front.colour[0], 0.5 + 0.4886025119029199, 1e-12);
  EXPECT_NEAR(front.colour[1], 0.5, 1e-12);
  const ProjectedGaussian side = project_reference(m, 0, k, look_at({3, 0, 0}, {0, 0, 0}));
  EXPECT_NEAR(side.colour[0], 0.5, 1e-12);
  EXPECT_NEAR(side.colour[1], 0.5 + 0.4886025119029199, 1e-12);
  EXPECT_TRUE(side.visible);
}

TEST(SplatReference, GaussiansBehindTheCameraOrNearPlaneContributeNothing) {
  const Intrinsics k = camera();
  GaussianModel m;
  add(m, {0, 0, -2}, 0.5, 0.99, {1, 1, 1});
  add(m, {0, 0, 0.15}, 0.05, 0.99, {1, 1, 1});
  add(m, {0, 0, 0.1}, 0.01, 0.99, {-1, 1, 1});
  add(m, {0.1, 0, 0}, 0.01, 0.99, {-1, 1, 1});  // z = 0
  RenderSettings s;
  s.background = {0.1, 0.2, 0.3};
  const RenderResult r = render_reference(m, k, Pose{}, s);
  for (int j = 0; j < k.height; ++j)
    for (int i = 0; i < k.width; ++i) {
      EXPECT_EQ(r.rgb.at(i, j, 0), 0.1f);
      EXPECT_EQ(r.rgb.at(i, j, 2), 0.3f);
      EXPECT_EQ(r.alpha.at(i, j, 0), 0.0f);
      EXPECT_EQ(r.depth.at(i, j, 0), 0.0f);
    }
  for (std::size_t g = 0; g < m.size(); ++g) EXPECT_EQ(project_reference(m, g, k, Pose{}).cull, Cull::near_plane) << g;
  // Just beyond the near plane it is drawn.
  m.positions[5] = 0.2001f;
  EXPECT_TRUE(project_reference(m, 1, k, Pose{}).visible);
  // A different near plane moves the cut; z == near is culled.
  s.near = 0.05;
  EXPECT_TRUE(project_reference(m, 2, k, Pose{}, s).visible);
  s.near = static_cast<double>(m.positions[5]);
  EXPECT_EQ(project_reference(m, 1, k, Pose{}, s).cull, Cull::near_plane);
}

TEST(SplatReference, TwoOverlappingGaussiansCompositeInDepthOrder) {
  const Intrinsics k = camera();
  const Eigen::Vector3d front_c(0.9, 0.1, 0.1), back_c(0.1, 0.8, 0.2);
  GaussianModel ab, ba;
  add(ab, {0, 0, 2}, 0.06, 0.6, {dc_for(0.9), dc_for(0.1), dc_for(0.1)});
  add(ab, {0, 0, 3}, 0.09, 0.7, {dc_for(0.1), dc_for(0.8), dc_for(0.2)});
  add(ba, {0, 0, 3}, 0.09, 0.7, {dc_for(0.1), dc_for(0.8), dc_for(0.2)});
  add(ba, {0, 0, 2}, 0.06, 0.6, {dc_for(0.9), dc_for(0.1), dc_for(0.1)});
  const RenderResult r1 = render_reference(ab, k, Pose{}), r2 = render_reference(ba, k, Pose{});
  EXPECT_TRUE(images_equal(r1.rgb, r2.rgb));
  EXPECT_TRUE(images_equal(r1.alpha, r2.alpha));
  EXPECT_TRUE(images_equal(r1.depth, r2.depth));

  const double af = sigmoid(ab.opacity_logits[0]), abk = sigmoid(ab.opacity_logits[1]);
  const Eigen::Vector3d expected = front_c * af + back_c * abk * (1 - af) + Eigen::Vector3d::Ones() * (1 - af) * (1 - abk);
  EXPECT_LT((pixel(r1.rgb, 18, 14) - expected).norm(), 1e-6);
  EXPECT_NEAR(r1.alpha.at(18, 14, 0), 1 - (1 - af) * (1 - abk), 1e-6);
  EXPECT_NEAR(r1.depth.at(18, 14, 0), 2 * af + 3 * abk * (1 - af), 1e-6);

  // The wrong order gives a visibly different pixel, so the test above means something.
  const Eigen::Vector3d wrong = back_c * abk + front_c * af * (1 - abk) + Eigen::Vector3d::Ones() * (1 - af) * (1 - abk);
  EXPECT_GT((pixel(r1.rgb, 18, 14) - wrong).norm(), 0.05);

  // Equal depths: the lower index is in front.
  GaussianModel tie;
  add(tie, {0, 0, 2}, 0.06, 0.6, {dc_for(0.9), dc_for(0.1), dc_for(0.1)});
  add(tie, {0, 0, 2}, 0.06, 0.6, {dc_for(0.1), dc_for(0.8), dc_for(0.2)});
  const auto order = blend_order(project_all_reference(tie, k, Pose{}));
  EXPECT_EQ(order, (std::vector<std::size_t>{0, 1}));
  const RenderResult rt = render_reference(tie, k, Pose{});
  EXPECT_NEAR(rt.rgb.at(18, 14, 0), 0.9 * af + 0.1 * af * (1 - af) + (1 - af) * (1 - af), 1e-6);
}

TEST(SplatReference, EarlyTerminationStopsBeforeTransmittanceFallsBelow1e4) {
  // Opacity 0.95 at the centre pixel: T = 0.05, 0.0025, 1.25e-4, then 6.25e-6 < 1e-4, so
  // the fourth layer and everything behind it is not blended.
  const Intrinsics k = camera();
  GaussianModel three, many;
  const double colours[8] = {0.9, 0.6, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0};
  for (int l = 0; l < 8; ++l) {
    const Eigen::Vector3d dc = Eigen::Vector3d::Constant(dc_for(colours[l]));
    if (l < 3) add(three, {0, 0, 2.0 + l}, 0.05 * (1 + l), 0.95, dc);
    add(many, {0, 0, 2.0 + l}, 0.05 * (1 + l), 0.95, dc);
  }
  const RenderResult r3 = render_reference(three, k, Pose{}), r8 = render_reference(many, k, Pose{});
  const double a = sigmoid(three.opacity_logits[0]);
  const double expected = 0.9 * a + 0.6 * a * (1 - a) + 0.3 * a * (1 - a) * (1 - a) + std::pow(1 - a, 3);
  EXPECT_NEAR(r8.rgb.at(18, 14, 0), expected, 1e-7);
  EXPECT_EQ(r8.rgb.at(18, 14, 0), r3.rgb.at(18, 14, 0));
  EXPECT_EQ(r8.alpha.at(18, 14, 0), r3.alpha.at(18, 14, 0));
  EXPECT_NEAR(r8.alpha.at(18, 14, 0), 1 - std::pow(1 - a, 3), 1e-7);
  EXPECT_NEAR(r8.depth.at(18, 14, 0), 2 * a + 3 * a * (1 - a) + 4 * a * (1 - a) * (1 - a), 1e-6);
  // Away from the centre the layers are thinner and the later ones do show.
  EXPECT_NE(r8.rgb.at(18 + 6, 14, 0), r3.rgb.at(18 + 6, 14, 0));

  // The alpha cap: opacity 0.999 blends as 0.99.
  GaussianModel capped;
  add(capped, {0, 0, 2}, 0.05, 0.999, Eigen::Vector3d::Constant(dc_for(0.0)));
  EXPECT_NEAR(render_reference(capped, k, Pose{}).alpha.at(18, 14, 0), 0.99, 1e-7);
}

TEST(SplatReference, BackgroundShowsThroughTransmittance) {
  const Intrinsics k = camera(20, 11);
  RenderSettings s;
  s.background = {0.25, 0.5, 0.75};
  const RenderResult empty = render_reference(GaussianModel{}, k, Pose{}, s);
  for (int j = 0; j < 11; ++j)
    for (int i = 0; i < 20; ++i) {
      EXPECT_EQ(pixel(empty.rgb, i, j), Eigen::Vector3d(0.25, 0.5, 0.75));
      EXPECT_EQ(empty.alpha.at(i, j, 0), 0.0f);
    }
  GaussianModel m;
  add(m, {0, 0, 2}, 0.05, 0.5, Eigen::Vector3d::Constant(dc_for(0.0)));
  const RenderResult r = render_reference(m, k, Pose{}, s);
  const double a = sigmoid(m.opacity_logits[0]);
  // W = 20: the axis lands on pixel 9.5 horizontally; H = 11 on row 5.
  const double alpha = a * std::exp(-0.5 * 0.25 / project_reference(m, 0, k, Pose{}).cov2d[0]);
  EXPECT_NEAR(r.alpha.at(9, 5, 0), alpha, 1e-6);
  EXPECT_NEAR(r.rgb.at(9, 5, 1), 0.5 * (1 - alpha), 1e-6);
}

TEST(SplatReference, TileRectangleDecidesWhoContributes) {
  // Variance 1.4 px^2 (isotropic): radius = ceil(3 sqrt(1.4 + sqrt(0.1))) = 4. With the
  // mean at x = 12.5 the rectangle is tiles [0, int((12.5 + 4 + 15) / 16)) = [0, 1), so
  // pixel 16 (tile 1) gets nothing although exp(power) there is exp(-3.5^2 / 2.8) ~ 0.0126.
  const Intrinsics k = camera(37, 29);
  const double z = 2.0;
  const double s = std::sqrt(1.1) * z / k.fx;
  GaussianModel m;
  add(m, {(12.5 - 18.0) * z / k.fx, 0, z}, s, 0.99, Eigen::Vector3d::Constant(dc_for(0.0)));
  const ProjectedGaussian p = project_reference(m, 0, k, Pose{});
  ASSERT_TRUE(p.visible);
  EXPECT_NEAR(p.mean2d.x(), 12.5, 1e-6);
  EXPECT_NEAR(p.cov2d[0], 1.4, 0.02);  // plus the off-axis term of J
  EXPECT_EQ(p.cov2d[1], 0.0);
  EXPECT_EQ(p.radius, 4);
  EXPECT_EQ(p.rect_min, Eigen::Vector2i(0, 0));
  EXPECT_EQ(p.rect_max, Eigen::Vector2i(1, 2));  // rows: [int(10 / 16), int(33 / 16)) = [0, 2)

  const RenderResult r = render_reference(m, k, Pose{});
  const double a = sigmoid(m.opacity_logits[0]);
  const double would_be = a * std::exp(-0.5 * 3.5 * 3.5 / p.cov2d[0]);
  ASSERT_GT(would_be, 1.0 / 255.0);  // pixel 16 would be blended without the tile rule
  EXPECT_EQ(r.alpha.at(16, 14, 0), 0.0f);
  EXPECT_EQ(pixel(r.rgb, 16, 14), Eigen::Vector3d::Ones());
  EXPECT_NEAR(r.alpha.at(15, 14, 0), a * std::exp(-0.5 * 2.5 * 2.5 / p.cov2d[0]), 1e-6);

  // With 8-pixel tiles pixel 16 lies in tile 2 = int((12.5 + 4 + 7) / 8): now it is blended.
  RenderSettings s8;
  s8.tile = 8;
  const ProjectedGaussian p8 = project_reference(m, 0, k, Pose{}, s8);
  EXPECT_EQ(p8.rect_max.x(), 2);
  EXPECT_EQ(p8.rect_min.x(), 1);  // int((12.5 - 4) / 8)
  const RenderResult r8 = render_reference(m, k, Pose{}, s8);
  EXPECT_NEAR(r8.alpha.at(16, 14, 0), 0.0, 1e-9);  // tile 2 is outside [1, 2) too
  EXPECT_NEAR(r8.alpha.at(15, 14, 0), a * std::exp(-0.5 * 2.5 * 2.5 / p.cov2d[0]), 1e-6);
  EXPECT_EQ(r8.alpha.at(7, 14, 0), 0.0f);  // tile 0 excluded on the low side

  // Low side with a wide Gaussian: sigma = 10 px, radius = ceil(3 sqrt(100.3 + sqrt(0.1)))
  // = 31; mean at 47.5: rect_min = int(16.5 / 16) = 1, so pixel 15 (distance 32.5,
  // exp(power) = exp(-5.28) ~ 0.0051 > 1/255) gets nothing.
  const Intrinsics wide = camera(101, 29);
  GaussianModel w;
  add(w, {(47.5 - 50.0) * z / wide.fx, 0, z}, 10.0 * z / wide.fx, 0.99, Eigen::Vector3d::Constant(dc_for(0.0)));
  const ProjectedGaussian pw = project_reference(w, 0, wide, Pose{});
  EXPECT_EQ(pw.radius, 31);
  EXPECT_EQ(pw.rect_min.x(), 1);
  ASSERT_GT(sigmoid(w.opacity_logits[0]) * std::exp(-0.5 * 32.5 * 32.5 / pw.cov2d[0]), 1.0 / 255.0);
  const RenderResult rw = render_reference(w, wide, Pose{});
  EXPECT_EQ(rw.alpha.at(15, 14, 0), 0.0f);
  EXPECT_GT(rw.alpha.at(16, 14, 0), 0.0f);
}

TEST(SplatReference, FaintGaussiansKeepOnlyTheTilesTheAlphaCutCanReach) {
  // sigma = 10 px, opacity 0.02: reach = sqrt(2 ln 5.1) = 1.805, so the box is +-18.6 px
  // against 3DGS's radius 31. Mean at x = 40: 3DGS's tiles [0, 5), the box's [1, 4).
  const Intrinsics wide = camera(101, 29);
  const double z = 2.0;
  GaussianModel m;
  add(m, {(40.0 - 50.0) * z / wide.fx, 0, z}, 10.0 * z / wide.fx, 0.02, Eigen::Vector3d::Constant(dc_for(0.0)));
  const ProjectedGaussian p = project_reference(m, 0, wide, Pose{});
  ASSERT_TRUE(p.visible);
  EXPECT_EQ(p.radius, 31);
  EXPECT_NEAR(p.extent.x(), kExtentMargin * std::sqrt(2 * std::log(255 * p.opacity)) * std::sqrt(p.cov2d[0]), 1e-9);
  EXPECT_NEAR(p.extent.x(), 18.6, 0.1);  // cov2d[0] = 104 with the off-axis term of J, 1 % margin
  EXPECT_EQ(p.rect_min.x(), 1);
  EXPECT_EQ(p.rect_max.x(), 4);
  // Pixel 15 (tile 0) and pixel 64 (tile 4) are beyond the cut, as the box says.
  EXPECT_LT(p.opacity * std::exp(-0.5 * 25.0 * 25.0 / p.cov2d[0]), 1.0 / 255.0);
  EXPECT_LT(p.opacity * std::exp(-0.5 * 24.0 * 24.0 / p.cov2d[0]), 1.0 / 255.0);
  const RenderResult r = render_reference(m, wide, Pose{});
  EXPECT_GT(r.alpha.at(40, 14, 0), 0.019f);
  EXPECT_EQ(r.alpha.at(15, 14, 0), 0.0f);

  // Opacity 0.003 < 1/255: nothing can pass the cut anywhere.
  GaussianModel t;
  add(t, {0, 0, z}, 10.0 * z / wide.fx, 0.003, Eigen::Vector3d::Constant(dc_for(0.0)));
  EXPECT_EQ(project_reference(t, 0, wide, Pose{}).cull, Cull::transparent);
  for (float a : render_reference(t, wide, Pose{}).alpha.pixels) EXPECT_EQ(a, 0.0f);
}

// 3DGS's getRect with its square radius, [x0, x1, y0, y1) in tiles.
static std::array<int, 4> rect_3dgs(const ProjectedGaussian& p, const Intrinsics& k, int tile) {
  const double r = p.radius;
  const auto bound = [&](double v, int grid) { return std::min(grid, std::max(0, static_cast<int>(std::max(-1.0, v / tile)))); };
  const int gx = (k.width + tile - 1) / tile, gy = (k.height + tile - 1) / tile;
  return {bound(p.mean2d.x() - r, gx), bound(p.mean2d.x() + r + tile - 1, gx), bound(p.mean2d.y() - r, gy),
          bound(p.mean2d.y() + r + tile - 1, gy)};
}

// The same compositing written directly from 3DGS's definition: every projected Gaussian
// (transparent and off-screen ones too) in blend order, 3DGS's rectangle tested inside
// the pixel loop, no pre-filtering. Equal images show that the reference's smaller
// rectangles drop nothing the alpha cut keeps.
static RenderResult render_naive(const GaussianModel& m, const Intrinsics& k, const Pose& cw, const RenderSettings& s) {
  const auto proj = project_all_reference(m, k, cw, s);
  std::vector<std::size_t> order;
  for (std::size_t g = 0; g < proj.size(); ++g)
    if (proj[g].cull == Cull::none || proj[g].cull == Cull::transparent || proj[g].cull == Cull::off_screen)
      order.push_back(g);
  std::stable_sort(order.begin(), order.end(), [&](std::size_t x, std::size_t y) { return proj[x].depth < proj[y].depth; });
  std::vector<std::array<int, 4>> rects(proj.size());
  for (std::size_t g : order) rects[g] = rect_3dgs(proj[g], k, s.tile);
  RenderResult r{Image(k.width, k.height, 3), Image(k.width, k.height, 1), Image(k.width, k.height, 1)};
  for (int j = 0; j < k.height; ++j)
    for (int i = 0; i < k.width; ++i) {
      double T = 1, D = 0;
      Eigen::Vector3d C = Eigen::Vector3d::Zero();
      for (std::size_t g : order) {
        const auto& p = proj[g];
        const int tx = i / s.tile, ty = j / s.tile;
        const std::array<int, 4>& rect = rects[g];
        if (tx < rect[0] || tx >= rect[1] || ty < rect[2] || ty >= rect[3]) continue;
        const Eigen::Vector2d d = p.mean2d - Eigen::Vector2d(i, j);
        const double power = -0.5 * (p.conic[0] * d.x() * d.x() + p.conic[2] * d.y() * d.y()) - p.conic[1] * d.x() * d.y();
        if (power > 0) continue;
        const double alpha = std::min(0.99, p.opacity * std::exp(power));
        if (alpha < 1.0 / 255.0) continue;
        if (T * (1 - alpha) < 1e-4) break;
        C += p.colour * alpha * T;
        D += p.depth * alpha * T;
        T *= 1 - alpha;
      }
      const Eigen::Vector3d rgb = C + T * s.background;
      for (int c = 0; c < 3; ++c) r.rgb.at(i, j, c) = static_cast<float>(rgb[c]);
      r.alpha.at(i, j, 0) = static_cast<float>(1 - T);
      r.depth.at(i, j, 0) = static_cast<float>(D);
    }
  return r;
}

static RandomSceneOptions hard_cases(const Intrinsics& k, const Pose& cam) {
  RandomSceneOptions o;
  o.camera = cam;
  o.tan_half_x = k.width / (2 * k.fx);
  o.tan_half_y = k.height / (2 * k.fy);
  o.behind_fraction = 0.1;
  o.large_fraction = 0.05;
  o.small_fraction = 0.1;
  o.flat_fraction = 0.1;
  o.border_fraction = 0.15;
  o.faint_fraction = 0.1;
  return o;
}

TEST(SplatReference, RandomHardScenesMatchTheDefinitionWrittenOut) {
  const Pose cam = look_at({0.5, -0.3, -1.0}, {0, 0, 3});
  for (const auto& [w, h, tile] : {std::tuple{37, 29, 16}, {50, 33, 8}, {17, 16, 16}}) {
    const Intrinsics k = camera(w, h, 40);
    for (int degree = 0; degree <= 3; ++degree) {
      const GaussianModel m = random_scene(10 * degree + w, 400, degree, hard_cases(k, cam));
      RenderSettings s;
      s.tile = tile;
      s.background = {0.3, 0.6, 0.9};
      const RenderResult a = render_reference(m, k, cam, s), b = render_naive(m, k, cam, s);
      EXPECT_TRUE(images_equal(a.rgb, b.rgb)) << w << "x" << h << " degree " << degree;
      EXPECT_TRUE(images_equal(a.alpha, b.alpha));
      EXPECT_TRUE(images_equal(a.depth, b.depth));
      for (float v : a.alpha.pixels) {
        EXPECT_GE(v, 0.0f);
        EXPECT_LE(v, 1.0f);
      }
      for (float v : a.rgb.pixels) EXPECT_TRUE(std::isfinite(v));
      // Every hard case is present: culled behind, drawn flat, drawn at the border.
      const auto proj = project_all_reference(m, k, cam, s);
      int near = 0, visible = 0, flat_visible = 0;
      for (std::size_t g = 0; g < m.size(); ++g) {
        near += proj[g].cull == Cull::near_plane;
        visible += proj[g].visible;
        const bool flat = m.log_scales[3 * g] == -20.0f || m.log_scales[3 * g + 1] == -20.0f || m.log_scales[3 * g + 2] == -20.0f;
        flat_visible += flat && proj[g].visible;
      }
      EXPECT_GT(near, 15);
      EXPECT_GT(visible, 250);
      EXPECT_GT(flat_visible, 15);
    }
  }
}

TEST(SplatReference, ProjectionAgreesWithIndependentComputations) {
  using AD = Eigen::AutoDiffScalar<Eigen::Vector3d>;
  const Intrinsics k = [] {
    Intrinsics c = camera(61, 47, 55);
    c.fy = 60;  // non-square pixels and an off-centre principal point
    c.cx = 29.0;
    c.cy = 25.5;
    return c;
  }();
  const Pose cam = look_at({1, -0.5, -2}, {0, 0, 2});
  RandomSceneOptions o = hard_cases(k, cam);
  o.behind_fraction = 0;
  const GaussianModel m = random_scene(5, 300, 2, o);
  int checked = 0;
  for (std::size_t g = 0; g < m.size(); ++g) {
    const ProjectedGaussian p = project_reference(m, g, k, cam);
    const Eigen::Vector3d X(m.positions[3 * g], m.positions[3 * g + 1], m.positions[3 * g + 2]);
    // Pinhole with the 3x3 intrinsic matrix, then the half-pixel shift.
    Eigen::Matrix3d K;
    K << k.fx, 0, k.cx, 0, k.fy, k.cy, 0, 0, 1;
    const Eigen::Vector3d Xc = cam.R * X + cam.t;
    const Eigen::Vector2d uv = (K * Xc).hnormalized() - Eigen::Vector2d(0.5, 0.5);
    if (p.cull == Cull::near_plane) {
      EXPECT_LE(Xc.z(), 0.2);
      continue;
    }
    EXPECT_NEAR(p.depth, Xc.z(), 1e-12);
    if (!p.visible && p.cull != Cull::off_screen && p.cull != Cull::transparent) continue;
    EXPECT_LT((p.mean2d - uv).norm(), 1e-9) << g;

    // Covariance: world Sigma from an independent rotation (angle-axis of the quaternion)
    // pushed through the autodiff Jacobian of the projection of a world point. Only where
    // the 1.3 tan(fov) clamp is inactive (elsewhere the Jacobian is, by definition, not
    // the true derivative).
    const double lx = 1.3 * k.width / (2 * k.fx), ly = 1.3 * k.height / (2 * k.fy);
    if (std::abs(Xc.x() / Xc.z()) >= lx || std::abs(Xc.y() / Xc.z()) >= ly) continue;
    Eigen::Matrix<AD, 3, 1> Xa;
    for (int a = 0; a < 3; ++a) Xa[a] = AD(X[a], 3, a);
    const Eigen::Matrix<AD, 3, 1> Xca = cam.R.cast<AD>() * Xa + cam.t.cast<AD>();
    const AD u = k.fx * Xca.x() / Xca.z() + k.cx, v = k.fy * Xca.y() / Xca.z() + k.cy;
    Eigen::Matrix<double, 2, 3> J;
    J.row(0) = u.derivatives().transpose();
    J.row(1) = v.derivatives().transpose();
    const Eigen::Vector4d q4(m.rotations[4 * g], m.rotations[4 * g + 1], m.rotations[4 * g + 2], m.rotations[4 * g + 3]);
    const Eigen::Vector4d qn = q4.normalized();
    const double angle = 2 * std::atan2(qn.tail<3>().norm(), qn[0]);
    const Eigen::Vector3d axis = qn.tail<3>().norm() > 0 ? Eigen::Vector3d(qn.tail<3>().normalized()) : Eigen::Vector3d::UnitX();
    const Eigen::Matrix3d R = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
    Eigen::Matrix3d S2 = Eigen::Matrix3d::Zero();
    for (int a = 0; a < 3; ++a) S2(a, a) = std::exp(2.0 * m.log_scales[3 * g + a]);
    const Eigen::Matrix2d cov = J * R * S2 * R.transpose() * J.transpose() + 0.3 * Eigen::Matrix2d::Identity();
    const double scale = cov.norm();
    EXPECT_NEAR(p.cov2d[0], cov(0, 0), 1e-9 * scale) << g;
    EXPECT_NEAR(p.cov2d[1], cov(0, 1), 1e-9 * scale) << g;
    EXPECT_NEAR(p.cov2d[2], cov(1, 1), 1e-9 * scale) << g;
    if (!p.visible) continue;
    // Conic is the inverse; the radius bounds 3 sqrt of the largest eigenvalue.
    Eigen::Matrix2d conic;
    conic << p.conic[0], p.conic[1], p.conic[1], p.conic[2];
    EXPECT_LT((conic * cov - Eigen::Matrix2d::Identity()).norm(), 1e-6) << g;
    const double lmax = Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(cov).eigenvalues().maxCoeff();
    EXPECT_GE(p.radius, 3 * std::sqrt(lmax) - 1e-9);
    const double mid = 0.5 * (cov(0, 0) + cov(1, 1));
    if (mid * mid - cov.determinant() > 0.1) {
      EXPECT_EQ(p.radius, static_cast<int>(std::ceil(3 * std::sqrt(lmax) - 1e-12)));
    }
    // The alpha-cut box holds the ellipse opacity exp(power) = 1/255 (sampled on it).
    const double reach = std::sqrt(2 * std::log(255 * p.opacity));
    const Eigen::Matrix2d L = Eigen::LLT<Eigen::Matrix2d>(cov).matrixL();
    for (int t = 0; t < 64; ++t) {
      const double phi = 2 * std::numbers::pi * t / 64;
      const Eigen::Vector2d d = reach * (L * Eigen::Vector2d(std::cos(phi), std::sin(phi)));
      EXPECT_LE(std::abs(d.x()), p.extent.x() * (1 + 1e-9)) << g;
      EXPECT_LE(std::abs(d.y()), p.extent.y() * (1 + 1e-9)) << g;
    }
    ++checked;
  }
  EXPECT_GT(checked, 100);
}

TEST(SplatReference, JacobianClampsOffAxisPoints) {
  // x/z = 1.0 with W / (2 fx) = 0.37 -> clamped to 1.3 * 0.37 = 0.481 in J only.
  const Intrinsics k = camera(37, 29, 50);
  GaussianModel m;
  const double z = 2;
  add(m, {1.0 * z, 0, z}, 0.1, 0.9, {0, 0, 0});
  const ProjectedGaussian p = project_reference(m, 0, k, Pose{});
  const double s2 = std::exp(2.0 * m.log_scales[0]);
  const double tx = 1.3 * 37 / (2 * 50.0) * z;
  const double j00 = k.fx / z, j02 = -k.fx * tx / (z * z);
  EXPECT_NEAR(p.cov2d[0], (j00 * j00 + j02 * j02) * s2 + 0.3, 1e-9);
  EXPECT_NEAR(p.cov2d[2], std::pow(k.fy / z, 2) * s2 + 0.3, 1e-9);
  EXPECT_NEAR(p.mean2d.x(), k.fx * 1.0 + k.cx - 0.5, 1e-9);  // the mean is not clamped
  EXPECT_EQ(p.cull, Cull::off_screen);
}

TEST(SplatReference, QuaternionNormAndFlatGaussiansAreHandled) {
  const Intrinsics k = camera();
  GaussianModel m = random_scene(9, 50, 1, hard_cases(k, Pose{}));
  GaussianModel scaled = m;
  for (float& q : scaled.rotations) q *= 4.0f;  // exact in float
  const auto a = project_all_reference(m, k, Pose{}), b = project_all_reference(scaled, k, Pose{});
  for (std::size_t g = 0; g < m.size(); ++g) {
    EXPECT_EQ(a[g].cull, b[g].cull);
    EXPECT_LT((a[g].cov2d - b[g].cov2d).norm(), 1e-9 * (1 + a[g].cov2d.norm()));
  }
  // A Gaussian flat along the viewing axis and one flat across it: the low-pass keeps det > 0.
  GaussianModel flat;
  add(flat, {0, 0, 2}, 0.05, 0.9, {0, 0, 0});
  add(flat, {0.1, 0, 2}, 0.05, 0.9, {0, 0, 0});
  flat.log_scales[2] = -20;                       // thin in z: a disc facing the camera
  flat.log_scales[3] = flat.log_scales[4] = -20;  // a needle along z: a dot of 0.3 px^2
  const ProjectedGaussian d0 = project_reference(flat, 0, k, Pose{}), d1 = project_reference(flat, 1, k, Pose{});
  EXPECT_TRUE(d0.visible);
  EXPECT_TRUE(d1.visible);
  EXPECT_NEAR(d1.cov2d[0], 0.3 + std::pow(k.fx * 0.1 / 2 / 2, 2) * std::exp(2.0 * flat.log_scales[5]), 1e-9);
}

TEST(SplatReference, RigidMotionOfSceneAndCameraLeavesTheImage) {
  // Degree 0 (view-independent colour): moving everything by G changes nothing.
  const Intrinsics k = camera(41, 23, 35);
  const Pose cam = look_at({0, 0, -1}, {0, 0, 3});
  const GaussianModel m = random_scene(21, 300, 0, hard_cases(k, cam));
  const Eigen::Quaterniond qg(Eigen::AngleAxisd(0.7, Eigen::Vector3d(1, 2, 3).normalized()));
  const Eigen::Vector3d tg(0.3, -1, 2);
  GaussianModel moved = m;
  for (std::size_t g = 0; g < m.size(); ++g) {
    const Eigen::Vector3d p = qg * Eigen::Vector3d(m.positions[3 * g], m.positions[3 * g + 1], m.positions[3 * g + 2]) + tg;
    for (int a = 0; a < 3; ++a) moved.positions[3 * g + a] = static_cast<float>(p[a]);
    const Eigen::Quaterniond q = qg * Eigen::Quaterniond(m.rotations[4 * g], m.rotations[4 * g + 1], m.rotations[4 * g + 2], m.rotations[4 * g + 3]);
    moved.rotations[4 * g] = static_cast<float>(q.w());
    moved.rotations[4 * g + 1] = static_cast<float>(q.x());
    moved.rotations[4 * g + 2] = static_cast<float>(q.y());
    moved.rotations[4 * g + 3] = static_cast<float>(q.z());
  }
  Pose cam2;
  cam2.R = cam.R * qg.toRotationMatrix().transpose();
  cam2.t = cam.t - cam2.R * tg;
  const RenderResult a = render_reference(m, k, cam), b = render_reference(moved, k, cam2);
  // Only the float storage of the moved model differs.
  double max_diff = 0, sum_diff = 0;
  for (std::size_t i = 0; i < a.rgb.pixels.size(); ++i) {
    const double d = std::abs(a.rgb.pixels[i] - b.rgb.pixels[i]);
    max_diff = std::max(max_diff, d);
    sum_diff += d;
  }
  std::printf("rigid motion: max %.3g, mean %.3g\n", max_diff, sum_diff / a.rgb.pixels.size());
  EXPECT_LT(max_diff, 1e-3);
}

TEST(SplatReference, RejectsBadInput) {
  const Intrinsics k = camera();
  GaussianModel m = random_scene(1, 3, 0);
  m.positions[0] = std::numeric_limits<float>::quiet_NaN();
  EXPECT_THROW(render_reference(m, k, Pose{}), Error);
  EXPECT_THROW(render_reference(random_scene(1, 3, 0), camera(0, 10), Pose{}), Error);
  RenderSettings s;
  s.tile = 0;
  EXPECT_THROW(render_reference(random_scene(1, 3, 0), k, Pose{}, s), Error);
}

// Its speed is bench_render's output (the reference beside the device renderer).
TEST(SplatReference, FiftyThousandHardCaseGaussiansCoverTheFrame) {
  const Intrinsics k = camera(100, 75, 90);
  const Pose cam = look_at({0, 0, -1}, {0, 0, 3});
  const GaussianModel m = random_scene(2024, 50000, 3, hard_cases(k, cam));
  const RenderResult r = render_reference(m, k, cam);
  double mean_alpha = 0;
  for (float v : r.alpha.pixels) mean_alpha += v;
  EXPECT_GT(mean_alpha / r.alpha.pixels.size(), 0.9);
}
