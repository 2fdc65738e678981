// Device Adam against the C++ reference (torch.optim.Adam's update), the non-finite flag,
// and the exponential position learning-rate schedule.
#include <cmath>
#include <limits>
#include <random>

#include "engine/core/error.hpp"
#include "testkit/testkit.hpp"
#include "engine/train/adam.hpp"

using namespace splatpose;
using namespace splatpose::train;

namespace {

class TrainAdam : public testkit::DeviceTest {};

// Both variants of adam.comp: storage-buffer reads and texel reads (TEXEL_READS).
AdamSettings reads(bool texel) {
  AdamSettings s;
  s.texel_reads = texel;
  return s;
}

std::vector<float> random_floats(std::size_t n, float scale, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> d(0, scale);
  std::vector<float> v(n);
  for (float& x : v) x = d(rng);
  return v;
}

// One parameter tensor's device state: p, g, Adam's m and v (zero, as before step 1), and
// the non-finite flag word.
struct AdamBuffers {
  gpu::Buffer p, g, m, v, flags;
  AdamBuffers(gpu::Context& ctx, const std::vector<float>& p0, const std::vector<float>& g0, std::uint32_t flags0 = 0)
      : p(ctx, p0.size() * 4, "p"), g(ctx, p0.size() * 4, "g"), m(ctx, p0.size() * 4, "m"), v(ctx, p0.size() * 4, "v"),
        flags(ctx, 4, "flags") {
    EXPECT_EQ(g0.size(), p0.size());
    p.upload(p0);
    g.upload(g0);
    m.upload(std::vector<float>(p0.size(), 0.0f));
    v.upload(std::vector<float>(p0.size(), 0.0f));
    flags.upload(std::vector<std::uint32_t>{flags0});
  }
  // One step over the first `count` floats, waited for.
  void step(gpu::Context& ctx, Adam& adam, std::size_t count, float lr, int t, std::uint32_t flag_bit = 1) {
    gpu::Commands cmd(ctx);
    adam.record(cmd, p, g, m, v, count, lr, t, flags, flag_bit);
    cmd.submit_and_wait();
  }
};

TEST_F(TrainAdam, StepsMatchReference) {
  const std::size_t n = 1000 + 37;  // not a multiple of the workgroup
  for (bool texel : {false, true}) {
    SCOPED_TRACE(texel ? "texel reads" : "storage-buffer reads");
    std::vector<float> p = random_floats(n, 1, 1), m(n, 0), v(n, 0);
    AdamBuffers b(ctx(), p, std::vector<float>(n, 0.0f));
    Adam adam(ctx(), reads(texel));
    ASSERT_EQ(adam.takes_texel_reads(n), texel);
    const float lrs[] = {1e-3f, 5e-2f, 1.6e-4f, 2.5e-3f};
    for (int step = 1; step <= 4; ++step) {
      // Gradients of very different magnitudes (including exact zeros: eps = 1e-15 matters).
      std::vector<float> g = random_floats(n, step == 2 ? 1e-6f : 0.3f, 10 + step);
      for (std::size_t i = 0; i < n; i += 97) g[i] = 0;
      b.g.upload(g);
      b.step(ctx(), adam, n, lrs[step - 1], step);
      adam_reference(p, g, m, v, lrs[step - 1], step);
      const auto dp = b.p.download<float>(n), dm = b.m.download<float>(n), dv = b.v.download<float>(n);
      for (std::size_t i = 0; i < n; ++i) {
        ASSERT_NEAR(dp[i], p[i], 1e-6f * std::max(1.0f, std::abs(p[i]))) << "step " << step << " i " << i;
        // m = 0.9 m + 0.1 g cancels: compare to the rounding of its ~0.03-sized operands.
        ASSERT_NEAR(dm[i], m[i], 1e-6f * std::abs(m[i]) + 2e-8f) << "step " << step << " i " << i;
        ASSERT_NEAR(dv[i], v[i], 1e-5f * std::abs(v[i]) + 1e-20f);
      }
    }
    EXPECT_EQ(b.flags.download<std::uint32_t>(1)[0], 0u);
  }
}

TEST_F(TrainAdam, FirstStepMovesByTheLearningRate) {
  // m_hat / sqrt(v_hat) = sign(g) on step 1: each parameter moves by lr against its gradient.
  const std::size_t n = 5;
  const std::vector<float> g = {2.0f, -1e-4f, 0.0f, 30.0f, -7.0f};
  AdamBuffers b(ctx(), std::vector<float>(n, 1.0f), g);
  Adam adam(ctx());
  b.step(ctx(), adam, n, 0.01f, 1);
  const std::vector<float> expect = {0.99f, 1.01f, 1.0f, 0.99f, 1.01f};
  const auto dp = b.p.download<float>(n);
  for (std::size_t i = 0; i < n; ++i) EXPECT_NEAR(dp[i], expect[i], 1e-6f) << i;
}

TEST_F(TrainAdam, OnlyTheFirstCountFloatsChange) {
  // Whole vec4s, then 0-3 floats left over (adam.comp's tail invocation).
  const std::size_t n = 300;
  for (bool texel : {false, true})
    for (std::size_t count : {256u, 257u, 258u, 259u, 3u}) {
      SCOPED_TRACE(texel ? "texel reads" : "storage-buffer reads");
      AdamBuffers b(ctx(), std::vector<float>(n, 1.0f), std::vector<float>(n, 1.0f));
      Adam adam(ctx(), reads(texel));
      // Fewer than 4 floats: no whole texel to view, the storage-buffer kernel runs.
      ASSERT_EQ(adam.takes_texel_reads(count), texel && count >= 4);
      b.step(ctx(), adam, count, 0.1f, 1);
      const auto dp = b.p.download<float>(n);
      for (std::size_t i = 0; i < n; ++i) {
        if (i < count)
          ASSERT_NEAR(dp[i], 0.9f, 1e-6f) << "count " << count << " i " << i;
        else
          ASSERT_EQ(dp[i], 1.0f) << "count " << count << " i " << i;
      }
    }
}

TEST_F(TrainAdam, NonFiniteResultSetsItsFlag) {
  const std::size_t n = 600;
  std::vector<float> g(n, 0.5f);
  g[433] = std::numeric_limits<float>::quiet_NaN();
  for (bool texel : {false, true}) {
    AdamBuffers b(ctx(), std::vector<float>(n, 0.0f), g, 0x10);
    Adam adam(ctx(), reads(texel));
    b.step(ctx(), adam, n, 0.1f, 1, 0x4);
    EXPECT_EQ(b.flags.download<std::uint32_t>(1)[0], 0x14u) << texel;  // ORed into what was there
    EXPECT_TRUE(std::isnan(b.p.download<float>(n)[433])) << texel;
  }
}

TEST(TrainAdamSchedule, ExponentialLearningRate) {
  EXPECT_DOUBLE_EQ(exponential_lr(1.6e-4, 1.6e-6, 0, 100), 1.6e-4);
  EXPECT_NEAR(exponential_lr(1.6e-4, 1.6e-6, 50, 100), 1.6e-5, 1e-12);  // geometric midpoint
  EXPECT_NEAR(exponential_lr(1.6e-4, 1.6e-6, 100, 100), 1.6e-6, 1e-15);
  EXPECT_NEAR(exponential_lr(1.6e-4, 1.6e-6, 500, 100), 1.6e-6, 1e-15);  // constant after
}

TEST_F(TrainAdam, RejectsStepZeroAndSmallBuffers) {
  gpu::Buffer b(ctx(), 64, "b"), flags(ctx(), 4, "flags");
  Adam adam(ctx());
  gpu::Commands cmd(ctx());
  EXPECT_THROW(adam.record(cmd, b, b, b, b, 16, 0.1f, 0, flags, 1), Error);
  EXPECT_THROW(adam.record(cmd, b, b, b, b, 17, 0.1f, 1, flags, 1), Error);
}

}  // namespace
