#include "engine/train/loss.hpp"

#include <shaders/spirv.hpp>

#include <algorithm>
#include <cmath>
#include <span>

#include "engine/core/error.hpp"

namespace splatpose::train {

namespace {
constexpr std::uint32_t kWG = 256;
constexpr std::uint32_t kRun = 8;  // outputs per invocation of the blur passes: their RUN (loss_common.glsl)

// Mirrors the push block of shaders/train/loss_common.glsl.
struct LossPush {
  float weights[11];
  std::uint32_t width, height, planes;
  float scale_ssim, scale_l1;
};
static_assert(sizeof(LossPush) == 64);

struct ReducePush {
  std::uint32_t count;
  float inv_n, lambda;
};
}  // namespace

std::array<float, 11> ssim_window() {
  std::array<double, 11> g{};
  double sum = 0;
  for (int k = 0; k < 11; ++k) sum += g[k] = std::exp(-double((k - 5) * (k - 5)) / (2 * 1.5 * 1.5));
  std::array<float, 11> out{};
  for (int k = 0; k < 11; ++k) out[k] = float(g[k] / sum);
  return out;
}

ImageLoss::ImageLoss(const gpu::Context& ctx, float lambda_dssim, std::optional<bool> texel_reads)
    : ctx_(&ctx),
      lambda_(lambda_dssim),
      texel_reads_(texel_reads.value_or(ctx.info().prefers_texel_reads())),
      kernels_(ctx),
      reduce_(ctx, {.name = "loss_reduce",
                    .spirv = spirv::train_loss_reduce,
                    .bindings = gpu::storage_buffers(2),
                    .push_bytes = sizeof(ReducePush),
                    .spec = {kWG}}),
      blurred_(ctx, "ssim blurred moments"),
      deriv_(ctx, "ssim derivatives"),
      deriv_blurred_(ctx, "ssim derivatives (blurred)"),
      partials_(ctx, "loss partial sums"),
      values_(ctx, 8 * sizeof(float), "loss values") {
  passes(texel_reads_);  // built now, so a missing capability shows at construction
}

// Each pass reads its first `inputs` bindings, as float texels with texel reads, and
// writes the rest.
ImageLoss::Passes ImageLoss::passes(bool texels) {
  auto pass = [&](const char* name, std::span<const std::uint32_t> spirv, std::size_t bindings,
                  std::size_t inputs) -> const gpu::Kernel& {
    std::vector<gpu::BindingKind> kinds = gpu::storage_buffers(bindings);
    if (texels) std::fill_n(kinds.begin(), inputs, gpu::BindingKind::texel_float);
    return kernels_.get({.name = std::string(name) + (texels ? "_texel" : ""),
                         .spirv = spirv,
                         .bindings = std::move(kinds),
                         .push_bytes = sizeof(LossPush),
                         .spec = {kWG, kRun}});
  };
  return {pass("ssim_forward_h", spirv::train_ssim_forward_h({.texel_reads = texels}), 3, 2),
          pass("ssim_forward_v", spirv::train_ssim_forward_v({.texel_reads = texels}), 5, 3),
          pass("ssim_blur", spirv::train_ssim_blur({.texel_reads = texels}), 2, 1),
          pass("loss_grad", spirv::train_loss_grad({.texel_reads = texels}), 4, 3)};
}

bool ImageLoss::takes_texel_reads(int width, int height) const {
  // The largest view is the 15 blurred planes.
  return texel_reads_ && ctx_->info().fits_texel_view(15 * std::uint64_t(width) * std::uint64_t(height));
}

void ImageLoss::record(gpu::Commands& cmd, const gpu::Buffer& render, const gpu::Buffer& target, int width,
                       int height, const gpu::Buffer& grad) {
  if (width <= 0 || height <= 0) throw Error("loss: empty image size");
  const std::size_t hw = std::size_t(width) * height, n = 3 * hw;
  for (const gpu::Buffer* b : {&render, &target, &grad})
    if (b->size() < n * sizeof(float))
      throw Error("loss: buffer " + b->label() + " is smaller than a " + std::to_string(width) + "x" +
                  std::to_string(height) + " RGB image");
  const gpu::Buffer& blurred = blurred_.at_least(15 * hw * sizeof(float));
  const gpu::Buffer& deriv = deriv_.at_least(9 * hw * sizeof(float));
  const gpu::Buffer& deriv_blurred = deriv_blurred_.at_least(9 * hw * sizeof(float));
  // Row passes: one invocation per kRun pixels of a row; column passes: of a column.
  const std::uint64_t row_runs = std::uint64_t(height) * gpu::ceil_div(std::uint64_t(width), kRun);
  const std::uint64_t column_runs = std::uint64_t(width) * gpu::ceil_div(std::uint64_t(height), kRun);
  const std::uint64_t groups = gpu::ceil_div(3 * column_runs, kWG);  // ssim_forward_v's partial sums
  const gpu::Buffer& partials = partials_.at_least(groups * 4 * sizeof(float));

  LossPush p{};
  const std::array<float, 11> w = ssim_window();
  std::copy(w.begin(), w.end(), p.weights);
  p.width = std::uint32_t(width);
  p.height = std::uint32_t(height);
  p.scale_ssim = float(-double(lambda_) / double(n));
  p.scale_l1 = float((1.0 - double(lambda_)) / double(n));
  const gpu::DeviceInfo& info = ctx_->info();
  // Windows of exactly the planes used: the scratch buffers may be larger, and a texel view
  // of them must stay within the limit takes_texel_reads() checked.
  const gpu::Binding render_w(render, 0, n * sizeof(float)), target_w(target, 0, n * sizeof(float));
  const gpu::Binding blurred_w(blurred, 0, 15 * hw * sizeof(float));
  const gpu::Binding deriv_w(deriv, 0, 9 * hw * sizeof(float)), deriv_blurred_w(deriv_blurred, 0, 9 * hw * sizeof(float));
  const Passes k = passes(takes_texel_reads(width, height));
  cmd.dispatch(k.forward_h, {render_w, target_w, blurred_w}, p, gpu::groups_1d(gpu::ceil_div(3 * row_runs, kWG), info));
  cmd.dispatch(k.forward_v, {render_w, target_w, blurred_w, deriv_w, &partials}, p, gpu::groups_1d(groups, info));
  p.planes = 9;
  cmd.dispatch(k.blur, {deriv_w, deriv_blurred_w}, p, gpu::groups_1d(gpu::ceil_div(9 * row_runs, kWG), info));
  cmd.dispatch(k.grad, {render_w, target_w, deriv_blurred_w, &grad}, p, gpu::groups_1d(groups, info));
  cmd.dispatch(reduce_, {&partials, &values_}, ReducePush{std::uint32_t(groups), float(1.0 / double(n)), lambda_},
               gpu::Groups{1, 1, 1});
}

LossValues ImageLoss::read_values() const {
  const std::vector<float> v = values_.download<float>(5);
  return {v[0], v[1], v[2], v[3], v[4]};
}

LossValues loss_reference(const Image& x, const Image& y, double lambda, std::vector<double>* grad) {
  if (x.channels != 3 || y.channels != 3 || x.width != y.width || x.height != y.height)
    throw Error("loss reference: images must be RGB of one size");
  const int W = x.width, H = x.height;
  const double n = 3.0 * W * H;
  const double C1 = 0.01 * 0.01, C2 = 0.03 * 0.03;
  double g1[11], gs = 0;
  for (int k = 0; k < 11; ++k) gs += g1[k] = std::exp(-double((k - 5) * (k - 5)) / (2 * 1.5 * 1.5));
  for (double& v : g1) v /= gs;
  auto X = [&](int i, int j, int c) { return double(x.at(i, j, c)); };
  auto Y = [&](int i, int j, int c) { return double(y.at(i, j, c)); };

  LossValues out;
  // Derivatives of the SSIM map w.r.t. mu_x, E[x^2], E[xy] at each pixel, for the gradient.
  const std::size_t count = std::size_t(3) * W * H;
  std::vector<double> d_mu(count), d_exx(count), d_exy(count);
  double ssim_sum = 0, l1_sum = 0, se_sum = 0;
  for (int c = 0; c < 3; ++c)
    for (int j = 0; j < H; ++j)
      for (int i = 0; i < W; ++i) {
        double m1 = 0, m2 = 0, e11 = 0, e22 = 0, e12 = 0;
        for (int dj = -5; dj <= 5; ++dj)
          for (int di = -5; di <= 5; ++di) {
            const int ii = i + di, jj = j + dj;
            if (ii < 0 || ii >= W || jj < 0 || jj >= H) continue;  // zero padding
            const double w = g1[di + 5] * g1[dj + 5], a = X(ii, jj, c), b = Y(ii, jj, c);
            m1 += w * a;
            m2 += w * b;
            e11 += w * a * a;
            e22 += w * b * b;
            e12 += w * a * b;
          }
        const double s11 = e11 - m1 * m1, s22 = e22 - m2 * m2, s12 = e12 - m1 * m2;
        const double A = 2 * m1 * m2 + C1, B = 2 * s12 + C2, Cc = m1 * m1 + m2 * m2 + C1, D = s11 + s22 + C2;
        const double S = A * B / (Cc * D);
        ssim_sum += S;
        const std::size_t k = (std::size_t(c) * H + j) * W + i;
        d_mu[k] = (2 * m2 * (B - A) - 2 * m1 * S * (D - Cc)) / (Cc * D);
        d_exx[k] = -S / D;
        d_exy[k] = 2 * A / (Cc * D);
        const double d = X(i, j, c) - Y(i, j, c);
        l1_sum += std::abs(d);
        se_sum += d * d;
      }
  out.l1 = l1_sum / n;
  out.ssim = ssim_sum / n;
  out.mse = se_sum / n;
  out.psnr = -10 * std::log10(out.mse);
  out.loss = (1 - lambda) * out.l1 + lambda * (1 - out.ssim);
  if (grad) {
    grad->assign(count, 0.0);
    for (int c = 0; c < 3; ++c)
      for (int j = 0; j < H; ++j)
        for (int i = 0; i < W; ++i) {
          // d sum_p S(p) / d x(q) = sum_p w(p - q) [d_mu(p) + 2 x(q) d_exx(p) + y(q) d_exy(p)].
          double gm = 0, gxx = 0, gxy = 0;
          for (int dj = -5; dj <= 5; ++dj)
            for (int di = -5; di <= 5; ++di) {
              const int ii = i + di, jj = j + dj;
              if (ii < 0 || ii >= W || jj < 0 || jj >= H) continue;
              const double w = g1[di + 5] * g1[dj + 5];
              const std::size_t k = (std::size_t(c) * H + jj) * W + ii;
              gm += w * d_mu[k];
              gxx += w * d_exx[k];
              gxy += w * d_exy[k];
            }
          const double d = X(i, j, c) - Y(i, j, c);
          const double sign = d > 0 ? 1.0 : (d < 0 ? -1.0 : 0.0);
          const double dssim = gm + 2 * X(i, j, c) * gxx + Y(i, j, c) * gxy;
          (*grad)[(std::size_t(j) * W + i) * 3 + c] = (1 - lambda) * sign / n - lambda * dssim / n;
        }
  }
  return out;
}

}  // namespace splatpose::train
