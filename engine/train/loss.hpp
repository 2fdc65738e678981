#pragma once
// The 3DGS photometric loss on the device:
//   L = (1 - lambda) mean|x - y| + lambda (1 - mean SSIM(x, y)),  lambda = 0.2,
// SSIM per colour channel with the separable 11-tap Gaussian window (sigma 1.5), zero
// padding at the borders, C1 = 0.01^2, C2 = 0.03^2 (3DGS utils/loss_utils.py), its gradient
// dL/dx, and the loss value and PSNR reduced on the device (5 floats come back).
// Images are float H*W*3, RGB interleaved, x = the render, y = the target.
#include <array>
#include <optional>
#include <vector>

#include "engine/dataset/image.hpp"
#include "engine/vk/commands.hpp"

namespace splatpose::train {

struct LossValues {
  double loss = 0, l1 = 0, ssim = 0, mse = 0, psnr = 0;
};

// The normalised 1-D window: exp(-(k - 5)^2 / (2 1.5^2)) / sum, k = 0..10.
std::array<float, 11> ssim_window();

class ImageLoss {
 public:
  // texel_reads: read the inputs of the passes as texel buffers (the _texel kernels);
  // default: on CPU drivers, where a texel fetch is cheaper than a storage-buffer load.
  explicit ImageLoss(const gpu::Context& ctx, float lambda_dssim = 0.2f, std::optional<bool> texel_reads = {});

  // Records the loss of `render` against `target` (width x height) and writes dL/d render
  // to `grad` (same layout). The values are in values() once the submission completed.
  void record(gpu::Commands& cmd, const gpu::Buffer& render, const gpu::Buffer& target, int width, int height,
              const gpu::Buffer& grad);
  const gpu::Buffer& values() const { return values_; }
  LossValues read_values() const;  // after the submission
  // Whether record() at this size takes the texel kernels: chosen, and every view within
  // the device's texel limit.
  bool takes_texel_reads(int width, int height) const;

 private:
  struct Passes {  // the four blur passes
    const gpu::Kernel &forward_h, &forward_v, &blur, &grad;
  };
  const gpu::Context* ctx_;
  float lambda_;
  bool texel_reads_;
  gpu::KernelCache kernels_;  // the passes with and without texel reads
  Passes passes(bool texels);
  gpu::Kernel reduce_;
  gpu::ScratchBuffer blurred_, deriv_, deriv_blurred_, partials_;
  gpu::Buffer values_;
};

// Plain C++ reference in double precision, written for obviousness (2-D window, direct
// sums): the value, and dL/dx in `grad` (H*W*3 interleaved) when given.
LossValues loss_reference(const Image& render, const Image& target, double lambda_dssim,
                          std::vector<double>* grad = nullptr);

}  // namespace splatpose::train
