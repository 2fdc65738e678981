// Adaptive density control on crafted and random models: which Gaussians are cloned,
// split and pruned, the resulting counts and order, split samples, Adam moments following
// their Gaussians, the statistics, the opacity reset and the cap.
#include <cmath>
#include <random>

#include "engine/render/renderer.hpp"
#include "testkit/testkit.hpp"
#include "engine/train/density.hpp"

using namespace splatpose;
using namespace splatpose::train;

namespace {

class TrainDensity : public testkit::DeviceTest {};

float logit(double p) { return float(std::log(p / (1 - p))); }

// Moments with values that identify their Gaussian: m = 1000 g + 10 a + k / 100, v = -m.
std::vector<float> tagged_state(std::size_t n, const std::vector<float>& accum, const std::vector<float>& views) {
  std::vector<float> s;
  for (int a = 0; a < kAttributes; ++a)
    for (int which = 0; which < 2; ++which)
      for (std::size_t g = 0; g < n; ++g)
        for (std::size_t k = 0; k < kAttributeFloats[a]; ++k)
          s.push_back((which ? -1.0f : 1.0f) * float(1000 * g + 10 * a) + float(k) / 100);
  s.insert(s.end(), accum.begin(), accum.end());
  s.insert(s.end(), views.begin(), views.end());
  return s;
}

// Offset of (attribute a, moment which, Gaussian g, float k) in a state vector of n Gaussians.
std::size_t state_at(std::size_t n, int a, int which, std::size_t g, std::size_t k) {
  std::size_t off = 0;
  for (int b = 0; b < a; ++b) off += 2 * n * kAttributeFloats[b];
  return off + std::size_t(which) * n * kAttributeFloats[a] + g * kAttributeFloats[a] + k;
}

splat::GaussianModel numbered_model(std::size_t n) {
  splat::GaussianModel m;
  m.resize(n);
  m.sh_degree = 3;
  for (std::size_t g = 0; g < n; ++g) {
    for (int c = 0; c < 3; ++c) {
      m.positions[3 * g + c] = float(g) + 0.1f * c;
      m.log_scales[3 * g + c] = std::log(0.005f);  // small: 0.5 % of an extent of 1
      m.sh_dc[3 * g + c] = float(g) * 0.01f + c;
    }
    for (int k = 0; k < 45; ++k) m.sh_rest[g * 45 + k] = float(g) + k * 0.001f;
    m.opacity_logits[g] = logit(0.5);
    m.rotations[4 * g] = 1;
  }
  return m;
}

TEST_F(TrainDensity, CraftedCloneSplitPrune) {
  // extent 1: clone at or below 0.01, prune above 0.1 (big_scale); threshold 2e-4.
  const std::size_t n = 8;
  splat::GaussianModel m = numbered_model(n);
  std::vector<float> accum(n, 0), views(n, 1);
  accum[0] = 3e-4f;                                       // g0: clone
  accum[1] = 4e-4f, views[1] = 2;                         // g1: mean 2e-4 (>= threshold) and large: split
  for (int c = 0; c < 3; ++c) m.log_scales[3 + c] = std::log(0.05f);
  m.log_scales[3 + 1] = std::log(0.08f);                  //     max scale 0.08
  m.rotations[4] = 0.8f, m.rotations[5] = 0.6f;           //     rotated (unnormalised quaternion is fine)
  m.rotations[4] *= 2, m.rotations[5] *= 2;
  accum[2] = 1e-4f;                                       // g2: below threshold: kept
  m.opacity_logits[3] = logit(0.004);                     // g3: faint: pruned
  accum[4] = 1e-3f, m.opacity_logits[4] = logit(0.001);   // g4: selected but faint: pruned, no clone
  accum[5] = 1.0f, views[5] = 0;                          // g5: never seen: mean 0: kept
  for (int c = 0; c < 3; ++c) m.log_scales[18 + c] = std::log(0.12f);  // g6: too big: pruned
  accum[7] = 5e-4f;                                       // g7: split; children 0.15/1.6 < 0.1 survive
  for (int c = 0; c < 3; ++c) m.log_scales[21 + c] = std::log(0.15f);

  DeviceGaussians dg(ctx());
  dg.upload(m);
  dg.upload_state(tagged_state(n, accum, views));
  DensityControl dc(ctx());
  DensifySettings s;
  s.clone_max_scale = 0.01f;
  s.big_scale = 0.1f;
  s.seed = 42;
  s.iteration = 3000;
  const DensifyOutcome out = dc.densify(dg, s);
  EXPECT_EQ(out.before, 8u);
  EXPECT_FALSE(out.capped);
  const auto codes = dc.codes().download<std::uint32_t>(n);
  EXPECT_EQ(codes, (std::vector<std::uint32_t>{3, 4, 1, 0, 0, 1, 0, 4}));
  // Slots: g0, g0 clone, g1 child, g1 child, g2, g5, g7 child, g7 child.
  ASSERT_EQ(out.after, 8u);
  ASSERT_EQ(dg.size(), 8u);
  const splat::GaussianModel r = dg.download();
  const std::vector<int> source = {0, 0, 1, 1, 2, 5, 7, 7};
  const std::vector<bool> fresh = {false, true, true, true, false, false, true, true};
  const std::vector<int> child = {-1, -1, 0, 1, -1, -1, 0, 1};
  const std::vector<float> st = dg.download_state();
  for (std::size_t o = 0; o < 8; ++o) {
    const std::size_t g = std::size_t(source[o]);
    EXPECT_EQ(r.opacity_logits[o], m.opacity_logits[g]) << o;
    for (int k = 0; k < 4; ++k) EXPECT_EQ(r.rotations[4 * o + k], m.rotations[4 * g + k]) << o;
    for (int k = 0; k < 45; ++k) ASSERT_EQ(r.sh_rest[o * 45 + k], m.sh_rest[g * 45 + k]) << o;
    for (int c = 0; c < 3; ++c) {
      EXPECT_EQ(r.sh_dc[3 * o + c], m.sh_dc[3 * g + c]);
      const float expect_scale = m.log_scales[3 * g + c] - (child[o] >= 0 ? std::log(1.6f) : 0.0f);
      EXPECT_NEAR(r.log_scales[3 * o + c], expect_scale, 1e-6f) << o;
    }
    if (child[o] < 0) {
      for (int c = 0; c < 3; ++c) EXPECT_EQ(r.positions[3 * o + c], m.positions[3 * g + c]) << o;
    } else {
      // mean + R(q) (s * z) with the sample the shader draws.
      const Eigen::Vector3f z = split_normal_sample(42, 3000, std::uint32_t(g), std::uint32_t(child[o]));
      const Eigen::Quaternionf q(m.rotations[4 * g], m.rotations[4 * g + 1], m.rotations[4 * g + 2], m.rotations[4 * g + 3]);
      const Eigen::Vector3f sc(std::exp(m.log_scales[3 * g]), std::exp(m.log_scales[3 * g + 1]), std::exp(m.log_scales[3 * g + 2]));
      const Eigen::Vector3f expect =
          Eigen::Vector3f(m.positions[3 * g], m.positions[3 * g + 1], m.positions[3 * g + 2]) +
          q.normalized().toRotationMatrix() * sc.cwiseProduct(z);
      for (int c = 0; c < 3; ++c) EXPECT_NEAR(r.positions[3 * o + c], expect[c], 1e-5f) << o;
    }
    // Moments: the original keeps its own, new Gaussians start at zero.
    for (int a = 0; a < kAttributes; ++a)
      for (int which = 0; which < 2; ++which)
        for (std::size_t k = 0; k < kAttributeFloats[a]; ++k) {
          const float want = fresh[o] ? 0.0f : (which ? -1.0f : 1.0f) * float(1000 * g + 10 * std::size_t(a)) + float(k) / 100;
          ASSERT_EQ(st[state_at(8, a, which, o, k)], want) << "slot " << o << " attribute " << a;
        }
  }
  // The two children of one parent differ; statistics are zero again.
  EXPECT_NE(r.positions[6], r.positions[9]);
  for (std::size_t i = st.size() - 16; i < st.size(); ++i) EXPECT_EQ(st[i], 0.0f);
}

TEST(TrainDensitySample, IsStandardNormal) {
  double sum[3] = {0, 0, 0}, sq[3] = {0, 0, 0};
  const int n = 20000;
  for (int g = 0; g < n; ++g) {
    const Eigen::Vector3f z = split_normal_sample(7, 1000, std::uint32_t(g), std::uint32_t(g & 1));
    for (int c = 0; c < 3; ++c) {
      sum[c] += z[c];
      sq[c] += double(z[c]) * z[c];
    }
  }
  for (int c = 0; c < 3; ++c) {
    EXPECT_NEAR(sum[c] / n, 0.0, 0.03);
    EXPECT_NEAR(sq[c] / n, 1.0, 0.05);
  }
  EXPECT_NE(split_normal_sample(7, 1000, 3, 0), split_normal_sample(7, 1001, 3, 0));
  EXPECT_NE(split_normal_sample(7, 1000, 3, 0), split_normal_sample(8, 1000, 3, 0));
  EXPECT_EQ(split_normal_sample(7, 1000, 3, 0), split_normal_sample(7, 1000, 3, 0));
}

// Random models against a plain C++ statement of the rules.
TEST_F(TrainDensity, RandomModelsMatchTheRules) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<float> u(0, 1);
  for (std::size_t n : {1u, 255u, 10007u}) {
    splat::GaussianModel m = numbered_model(n);
    std::vector<float> accum(n), views(n);
    for (std::size_t g = 0; g < n; ++g) {
      for (int c = 0; c < 3; ++c) m.log_scales[3 * g + c] = std::log(0.001f + 0.2f * u(rng));
      m.opacity_logits[g] = logit(0.0001 + 0.02 * u(rng));
      views[g] = float(int(u(rng) * 4));
      accum[g] = views[g] * 4e-4f * u(rng);
    }
    DeviceGaussians dg(ctx());
    dg.upload(m);
    dg.upload_state(tagged_state(n, accum, views));
    DensityControl dc(ctx());
    DensifySettings s;
    s.clone_max_scale = 0.02f;
    s.big_scale = 0.15f;
    const DensifyOutcome out = dc.densify(dg, s);
    const auto codes = dc.codes().download<std::uint32_t>(n);
    std::size_t expect_total = 0;
    for (std::size_t g = 0; g < n; ++g) {
      const double grad = views[g] > 0 ? double(accum[g]) / views[g] : 0.0;
      double ms = 0;
      for (int c = 0; c < 3; ++c) ms = std::max(ms, double(std::exp(m.log_scales[3 * g + c])));
      const double op = 1 / (1 + std::exp(-double(m.opacity_logits[g])));
      const bool sel = grad >= 2e-4, clone = sel && ms <= 0.02, split = sel && !clone;
      const bool faint = op < 0.005, pruned = faint || ms > 0.15, cpruned = faint || ms / 1.6 > 0.15;
      // Values within float rounding of a threshold may go either way: skip those.
      if (std::abs(grad - 2e-4) < 1e-9 || std::abs(ms - 0.02) < 1e-6 || std::abs(op - 0.005) < 1e-6) continue;
      const std::uint32_t want = (!split && !pruned ? 1u : 0u) | (clone && !pruned ? 2u : 0u) | (split && !cpruned ? 4u : 0u);
      ASSERT_EQ(codes[g], want) << "n " << n << " g " << g;
    }
    for (std::uint32_t c : codes) expect_total += (c & 1) + ((c >> 1) & 1) + 2 * ((c >> 2) & 1);
    EXPECT_EQ(out.after, expect_total);
    EXPECT_EQ(dg.size(), expect_total);
    // The survivors keep their order: kept originals carry increasing tags.
    const std::vector<float> st = dg.download_state();
    float last = -1;
    for (std::size_t o = 0; o < dg.size(); ++o) {
      const float tag = st[state_at(dg.size(), 0, 0, o, 0)];
      if (tag == 0.0f) continue;  // new Gaussian (or g0, whose tag is 0)
      EXPECT_GT(tag, last);
      last = tag;
    }
  }
}

TEST_F(TrainDensity, CapTurnsDensificationIntoPruning) {
  const std::size_t n = 100;
  splat::GaussianModel m = numbered_model(n);
  m.opacity_logits[10] = logit(0.001);
  DeviceGaussians dg(ctx());
  dg.upload(m);
  dg.upload_state(tagged_state(n, std::vector<float>(n, 1.0f), std::vector<float>(n, 1.0f)));  // all selected
  DensityControl dc(ctx());
  DensifySettings s;
  s.clone_max_scale = 0.01f;
  s.max_gaussians = 150;  // cloning all would give 198
  const DensifyOutcome out = dc.densify(dg, s);
  EXPECT_TRUE(out.capped);
  EXPECT_EQ(out.after, 99u);
}

TEST_F(TrainDensity, StatisticsCountOnlyVisibleGaussians) {
  // Camera at the origin looking down +z (64x48, f 50); g0 in view, g1 behind, g2 off to
  // the side, g3 in view. Visibility is what the renderer drew (its per-Gaussian tiles).
  splat::GaussianModel m = numbered_model(4);
  const float pos[4][3] = {{0, 0, 3}, {0, 0, -2}, {40, 0, 3}, {0.2f, 0.1f, 2}};
  for (int g = 0; g < 4; ++g)
    for (int c = 0; c < 3; ++c) m.positions[3 * g + c] = pos[g][c];
  DeviceGaussians dg(ctx());
  dg.upload(m);
  DensityControl dc(ctx());
  Intrinsics k{64, 48, 50, 50, 32, 24};
  gpu::Buffer grad(ctx(), 4 * 8, "mean2d grad");
  grad.upload(std::vector<float>{3e-4f, 4e-4f, 1, 1, 1, 1, 0, 0});
  render::DeviceModel view(ctx());
  view.bind_external(dg.params(), dg.size(), 0);
  render::Renderer renderer(ctx());
  renderer.forward(view, k, Pose{});
  for (int rep = 0; rep < 2; ++rep) {
    gpu::Commands cmd(ctx());
    dc.record_stats(cmd, dg, renderer.visible_buffer(), grad);
    cmd.submit_and_wait();
  }
  const auto acc = dg.grad_accum().download<float>(4), views = dg.view_count().download<float>(4);
  EXPECT_NEAR(acc[0], 2 * 5e-4f, 1e-9f);
  EXPECT_EQ(acc[1], 0.0f);
  EXPECT_EQ(acc[2], 0.0f);
  EXPECT_EQ(acc[3], 0.0f);  // visible, zero gradient: counted but adds nothing
  EXPECT_EQ(views, (std::vector<float>{2, 0, 0, 2}));
}

TEST_F(TrainDensity, OpacityResetCapsAtOnePercentAndZeroesMoments) {
  splat::GaussianModel m = numbered_model(3);
  m.opacity_logits = {logit(0.9), logit(0.005), logit(0.02)};
  DeviceGaussians dg(ctx());
  dg.upload(m);
  dg.upload_state(tagged_state(3, {0, 0, 0}, {0, 0, 0}));
  DensityControl dc(ctx());
  gpu::Commands cmd(ctx());
  dc.record_opacity_reset(cmd, dg);
  cmd.submit_and_wait();
  const auto op = dg.param(Attribute::kOpacity).download<float>(3);
  EXPECT_NEAR(op[0], logit(0.01), 1e-6f);
  EXPECT_EQ(op[1], logit(0.005));
  EXPECT_NEAR(op[2], logit(0.01), 1e-6f);
  const std::vector<float> st = dg.download_state();
  for (std::size_t g = 0; g < 3; ++g) {
    EXPECT_EQ(st[state_at(3, Attribute::kOpacity, 0, g, 0)], 0.0f);
    EXPECT_EQ(st[state_at(3, Attribute::kOpacity, 1, g, 0)], 0.0f);
    EXPECT_EQ(st[state_at(3, Attribute::kLogScales, 0, g, 0)], float(1000 * g + 10));  // others untouched
  }
}

}  // namespace
