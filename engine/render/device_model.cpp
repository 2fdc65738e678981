#include "engine/render/device_model.hpp"

#include <string>

#include "engine/core/error.hpp"

namespace splatpose::render {


DeviceModel::DeviceModel(const gpu::Context& ctx) {
  for (const char* name : kNames) storage_.emplace_back(ctx, std::string("gaussian ") + name);
}

void DeviceModel::bind_external(const std::array<const gpu::Buffer*, kAttributes>& buffers, std::size_t count,
                                int sh_degree) {
  if (sh_degree < 0 || sh_degree > 3) throw Error("device model: SH degree " + std::to_string(sh_degree) + " is not 0..3");
  for (int a = 0; a < kAttributes; ++a) {
    if (!buffers[a]) throw Error(std::string("device model: no buffer bound for the gaussian ") + kNames[a]);
    if (buffers[a]->size() < count * kFloats[a] * sizeof(float))
      throw Error("device model: " + buffers[a]->label() + " holds fewer than " + std::to_string(count) + " Gaussians");
  }
  current_ = buffers;
  count_ = count;
  sh_degree_ = sh_degree;
}

void DeviceModel::upload(const splat::GaussianModel& model) {
  model.validate();
  count_ = model.size();
  sh_degree_ = model.sh_degree;
  for (int a = 0; a < kAttributes; ++a)
    current_[a] = &storage_[a].at_least(std::max<std::size_t>(count_, 1) * kFloats[a] * sizeof(float));
  current_[kPositions]->upload(model.positions);
  current_[kLogScales]->upload(model.log_scales);
  current_[kRotations]->upload(model.rotations);
  current_[kOpacity]->upload(model.opacity_logits);
  current_[kShDc]->upload(model.sh_dc);
  // The .ply order is per Gaussian, channel-major; the device wants one array per channel.
  std::vector<float> channel(count_ * 15);
  for (int c = 0; c < 3; ++c) {
    for (std::size_t g = 0; g < count_; ++g)
      for (int k = 0; k < 15; ++k) channel[g * 15 + k] = model.sh_rest[g * 45 + c * 15 + k];
    current_[kShRestR + c]->upload(channel);
  }
}

}  // namespace splatpose::render
