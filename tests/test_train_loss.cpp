// The device loss (0.8 L1 + 0.2 (1 - SSIM)), its gradient and PSNR against the float64
// C++ reference, and the reference's gradient against central finite differences.
#include <cmath>
#include <optional>
#include <random>

#include "engine/core/error.hpp"
#include "testkit/testkit.hpp"
#include "engine/train/loss.hpp"

using namespace splatpose;
using namespace splatpose::train;

namespace {

class TrainLoss : public testkit::DeviceTest {};

// A smooth random image plus per-pixel noise, so that both SSIM terms matter.
Image random_image(int w, int h, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  Image im(w, h, 3);
  const float a = u(rng) * 0.3f, b = u(rng) * 0.3f;
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c)
        im.at(x, y, c) = 0.5f + a * std::sin(0.3f * x + c) + b * std::cos(0.2f * y) + 0.15f * (u(rng) - 0.5f);
  return im;
}

// Target = render + offsets of at least 0.02 in magnitude: L1 stays differentiable under FD.
Image perturbed(const Image& im, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> u(0.02f, 0.2f);
  std::bernoulli_distribution sign(0.5);
  Image out = im;
  for (float& v : out.pixels) v += sign(rng) ? u(rng) : -u(rng);
  return out;
}

struct DeviceResult {
  LossValues values;
  std::vector<float> grad;
  bool took_texels = false;  // ImageLoss::takes_texel_reads at this size
};

// texel_reads: ImageLoss's choice of kernels (default: the device's).
DeviceResult run_device(gpu::Context& ctx, const Image& x, const Image& y, float lambda = 0.2f,
                        std::optional<bool> texel_reads = {}) {
  const std::size_t n = x.pixels.size();
  gpu::Buffer bx(ctx, n * 4, "render"), by(ctx, n * 4, "target"), bg(ctx, n * 4, "grad");
  bx.upload(x.pixels);
  by.upload(y.pixels);
  ImageLoss loss(ctx, lambda, texel_reads);
  gpu::Commands cmd(ctx);
  loss.record(cmd, bx, by, x.width, x.height, bg);
  cmd.submit_and_wait();
  return {loss.read_values(), bg.download<float>(n), loss.takes_texel_reads(x.width, x.height)};
}

TEST(TrainLossWindow, IsNormalisedAndSymmetric) {
  const auto w = ssim_window();
  double sum = 0;
  for (float v : w) sum += v;
  EXPECT_NEAR(sum, 1.0, 1e-6);
  for (int k = 0; k < 5; ++k) EXPECT_EQ(w[k], w[10 - k]);
  EXPECT_NEAR(w[5], 0.26601172, 1e-7);  // 1 / sum_k exp(-(k - 5)^2 / 4.5)
  EXPECT_NEAR(w[4] / w[5], std::exp(-1 / 4.5), 1e-6);
}

TEST_F(TrainLoss, ValueAndGradientMatchReference) {
  // Odd sizes (not multiples of the workgroup or of a blur run), and one large enough for
  // > 256 partial sums (3 x 700 x ceil(250 / 8) column runs = 263 workgroups).
  // Both kernel sets: storage-buffer reads (GPUs) and texel reads (CPU drivers).
  for (bool texels : {false, true})
  for (auto [w, h] : {std::pair{37, 29}, std::pair{8, 5}, std::pair{5, 9}, std::pair{700, 250}}) {
    const Image x = random_image(w, h, std::uint64_t(w)), y = perturbed(random_image(w, h, std::uint64_t(w)), 7);
    std::vector<double> ref_grad;
    const LossValues ref = loss_reference(x, y, 0.2, &ref_grad);
    const DeviceResult dev = run_device(ctx(), x, y, 0.2f, texels);
    // The texel kernels only where the 15 blurred planes fit the device's texel limit.
    const bool fits = 15ull * w * h <= ctx().info().max_texel_buffer_elements;
    EXPECT_EQ(dev.took_texels, texels && fits) << w << "x" << h;
    EXPECT_NEAR(dev.values.loss, ref.loss, 2e-6 + 1e-5 * ref.loss) << w << "x" << h << (texels ? " texels" : "");
    EXPECT_NEAR(dev.values.l1, ref.l1, 1e-5 * ref.l1);
    EXPECT_NEAR(dev.values.ssim, ref.ssim, 1e-5);
    EXPECT_NEAR(dev.values.mse, ref.mse, 1e-5 * ref.mse);
    EXPECT_NEAR(dev.values.psnr, ref.psnr, 1e-3);
    double max_ref = 0;
    for (double g : ref_grad) max_ref = std::max(max_ref, std::abs(g));
    ASSERT_GT(max_ref, 0);
    double max_err = 0;
    for (std::size_t i = 0; i < ref_grad.size(); ++i) max_err = std::max(max_err, std::abs(dev.grad[i] - ref_grad[i]));
    // float32 sums of ~121 window products per term: relative error ~1e-5 of the largest.
    EXPECT_LT(max_err, 1e-4 * max_ref) << w << "x" << h;
  }
}

TEST_F(TrainLoss, ReferenceGradientMatchesFiniteDifferences) {
  const int w = 14, h = 11;
  const Image x = random_image(w, h, 3), y = perturbed(x, 4);
  std::vector<double> grad;
  loss_reference(x, y, 0.2, &grad);
  const DeviceResult dev = run_device(ctx(), x, y);
  std::mt19937_64 rng(5);
  // Corners, edges (zero padding) and random interior samples.
  std::vector<std::size_t> picks = {0, 2, std::size_t(w - 1) * 3, std::size_t(h * w - 1) * 3 + 1};
  for (int k = 0; k < 40; ++k) picks.push_back(rng() % x.pixels.size());
  for (std::size_t i : picks) {
    // The reference reads floats, so step in float: h = 2^-10 is exact and keeps the L1
    // term linear (|x - y| >= 0.02); the SSIM term's curvature error is O(h^2) ~ 1e-6.
    const float step = 1.0f / 1024;
    Image xp = x, xm = x;
    xp.pixels[i] += step;
    xm.pixels[i] -= step;
    const double fd = (loss_reference(xp, y, 0.2).loss - loss_reference(xm, y, 0.2).loss) / (2.0 * step);
    EXPECT_NEAR(grad[i], fd, 1e-4 * std::abs(fd) + 1e-9) << "element " << i;
    EXPECT_NEAR(dev.grad[i], fd, 1e-3 * std::abs(fd) + 1e-8) << "element " << i;
  }
}

TEST_F(TrainLoss, MostlyIdenticalWhiteImagesMatchReference) {
  // The training case: white background equal in both, differences only on an object.
  Image x(128, 128, 3, 1.0f), y(128, 128, 3, 1.0f);
  const Image obj = random_image(40, 30, 21), other = perturbed(obj, 22);
  for (int j = 0; j < 30; ++j)
    for (int i = 0; i < 40; ++i)
      for (int c = 0; c < 3; ++c) {
        x.at(50 + i, 60 + j, c) = obj.at(i, j, c);
        y.at(50 + i, 60 + j, c) = other.at(i, j, c);
      }
  const LossValues ref = loss_reference(x, y, 0.2);
  const DeviceResult dev = run_device(ctx(), x, y);
  EXPECT_NEAR(dev.values.l1, ref.l1, 1e-5 * ref.l1);
  EXPECT_NEAR(dev.values.mse, ref.mse, 1e-5 * ref.mse);
  EXPECT_NEAR(dev.values.psnr, ref.psnr, 1e-3);
  EXPECT_NEAR(dev.values.ssim, ref.ssim, 1e-5);
}

TEST_F(TrainLoss, IdenticalImagesGiveZeroLossAndInfinitePsnr) {
  const Image x = random_image(20, 17, 9);
  const DeviceResult dev = run_device(ctx(), x, x);
  EXPECT_NEAR(dev.values.loss, 0.0, 1e-6);
  EXPECT_NEAR(dev.values.ssim, 1.0, 1e-6);
  EXPECT_EQ(dev.values.mse, 0.0);
  EXPECT_TRUE(std::isinf(dev.values.psnr) && dev.values.psnr > 0);
  for (float g : dev.grad) ASSERT_NEAR(g, 0.0f, 1e-7f);
}

TEST_F(TrainLoss, LambdaWeighsTheTerms) {
  const Image x = random_image(16, 16, 11), y = perturbed(x, 12);
  const DeviceResult l1_only = run_device(ctx(), x, y, 0.0f);
  const LossValues ref = loss_reference(x, y, 0.0);
  EXPECT_NEAR(l1_only.values.loss, ref.l1, 1e-6);
  const double n = double(x.pixels.size());
  for (std::size_t i = 0; i < x.pixels.size(); ++i) {
    const double sign = x.pixels[i] > y.pixels[i] ? 1 : -1;
    ASSERT_NEAR(l1_only.grad[i], sign / n, 1e-9);
  }
}

TEST_F(TrainLoss, RejectsBuffersSmallerThanTheImage) {
  gpu::Buffer small(ctx(), 16, "small"), big(ctx(), 10 * 10 * 12, "big");
  ImageLoss loss(ctx());
  gpu::Commands cmd(ctx());
  EXPECT_THROW(loss.record(cmd, small, big, 10, 10, big), Error);
  EXPECT_THROW(loss.record(cmd, big, big, 0, 10, big), Error);
}

}  // namespace
