#pragma once
// Adam on the device, as torch.optim.Adam (what 3DGS uses): betas (0.9, 0.999), eps 1e-15.
#include <cstdint>
#include <optional>
#include <vector>

#include "engine/vk/commands.hpp"

namespace splatpose::train {

struct AdamSettings {
  float beta1 = 0.9f, beta2 = 0.999f, eps = 1e-15f;
  // Read the operands through texel views (the TEXEL_READS variant of shaders/train/adam.comp). Default: on CPU
  // drivers. Either way a step over fewer than 4 floats, or more than the device's
  // texel-buffer size, uses the storage-buffer kernel.
  std::optional<bool> texel_reads;
};

class Adam {
 public:
  explicit Adam(const gpu::Context& ctx, AdamSettings settings = {});

  // One step (`step` = 1 for the first) over the first `count` floats of param, using
  // grad and the moments m, v. A non-finite parameter afterwards sets `flag_bit` in the
  // first uint of `flags`.
  void record(gpu::Commands& cmd, const gpu::Buffer& param, const gpu::Buffer& grad, const gpu::Buffer& m,
              const gpu::Buffer& v, std::size_t count, float lr, int step, const gpu::Buffer& flags,
              std::uint32_t flag_bit) const;
  // Whether a step over `count` floats reads through texel views (tests).
  bool takes_texel_reads(std::size_t count) const;

 private:
  const gpu::Context* ctx_;
  AdamSettings settings_;
  bool texel_reads_;
  mutable gpu::KernelCache kernels_;  // with and without texel reads
  const gpu::Kernel& kernel(bool texels) const;
};

// Plain C++ reference (double arithmetic, float storage), same update.
void adam_reference(std::vector<float>& param, const std::vector<float>& grad, std::vector<float>& m,
                    std::vector<float>& v, float lr, int step, const AdamSettings& settings = {});

// 3DGS get_expon_lr_func without the delay: log-linear from lr_init at step 0 to lr_final
// at max_steps, constant after.
double exponential_lr(double lr_init, double lr_final, int step, int max_steps);

}  // namespace splatpose::train
