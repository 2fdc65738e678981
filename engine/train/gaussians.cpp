#include "engine/train/gaussians.hpp"

#include <algorithm>

#include "engine/core/error.hpp"

namespace splatpose::train {


const gpu::Buffer& DeviceGaussians::Growable::at_least(const gpu::Context& ctx, std::size_t bytes) {
  if (!buffer || buffer->size() < bytes) {
    // Half again as much as before, so a growing model reallocates rarely.
    std::size_t grow = buffer ? std::max(bytes, buffer->size() + buffer->size() / 2) : bytes;
    grow = std::max<std::size_t>(bytes, std::min<std::size_t>(grow, ctx.info().max_storage_buffer_range));
    buffer.reset();
    buffer = std::make_unique<gpu::Buffer>(ctx, grow, label);
  }
  return *buffer;
}

DeviceGaussians::DeviceGaussians(const gpu::Context& ctx) : ctx_(&ctx) {
  for (int s = 0; s < 2; ++s)
    for (int a = 0; a < kAttributes; ++a) {
      const std::string name = std::string(attribute_name(a)) + (s ? " (B)" : " (A)");
      param_store_[s][a].label = "trained " + name;
      m_store_[s][a].label = "adam m " + name;
      v_store_[s][a].label = "adam v " + name;
    }
  accum_store_.label = "densification gradient sums";
  denom_store_.label = "densification view counts";
  reserve(0, 1);
  reserve(1, 1);
  accum_ = &accum_store_.at_least(ctx, 4);
  denom_ = &denom_store_.at_least(ctx, 4);
}

void DeviceGaussians::reserve(int s, std::size_t count) {
  count = std::max<std::size_t>(count, 1);
  for (int a = 0; a < kAttributes; ++a) {
    const std::size_t bytes = count * kAttributeFloats[a] * sizeof(float);
    param_[s][a] = &param_store_[s][a].at_least(*ctx_, bytes);
    m_[s][a] = &m_store_[s][a].at_least(*ctx_, bytes);
    v_[s][a] = &v_store_[s][a].at_least(*ctx_, bytes);
  }
}

void DeviceGaussians::upload(const splat::GaussianModel& model) {
  model.validate();
  count_ = model.size();
  sh_degree_ = model.sh_degree;
  reserve(current_, count_);
  const auto& p = param_[current_];
  p[Attribute::kPositions]->upload(model.positions);
  p[Attribute::kLogScales]->upload(model.log_scales);
  p[Attribute::kRotations]->upload(model.rotations);
  p[Attribute::kOpacity]->upload(model.opacity_logits);
  p[Attribute::kShDc]->upload(model.sh_dc);
  std::vector<float> channel(count_ * 15);
  for (int c = 0; c < 3; ++c) {
    for (std::size_t g = 0; g < count_; ++g)
      for (int k = 0; k < 15; ++k) channel[g * 15 + k] = model.sh_rest[g * 45 + c * 15 + k];
    p[Attribute::kShRestR + c]->upload(channel);
  }
  accum_ = &accum_store_.at_least(*ctx_, std::max<std::size_t>(count_, 1) * 4);
  denom_ = &denom_store_.at_least(*ctx_, std::max<std::size_t>(count_, 1) * 4);
  gpu::Commands cmd(*ctx_);
  record_zero_state(cmd);
  cmd.submit_and_wait();
}

splat::GaussianModel DeviceGaussians::download() const {
  splat::GaussianModel model;
  model.resize(count_);
  model.sh_degree = sh_degree_;
  const auto& p = param_[current_];
  if (count_ == 0) return model;
  p[Attribute::kPositions]->download(model.positions.data(), count_ * 12);
  p[Attribute::kLogScales]->download(model.log_scales.data(), count_ * 12);
  p[Attribute::kRotations]->download(model.rotations.data(), count_ * 16);
  p[Attribute::kOpacity]->download(model.opacity_logits.data(), count_ * 4);
  p[Attribute::kShDc]->download(model.sh_dc.data(), count_ * 12);
  for (int c = 0; c < 3; ++c) {
    const std::vector<float> channel = p[Attribute::kShRestR + c]->download<float>(count_ * 15);
    for (std::size_t g = 0; g < count_; ++g)
      for (int k = 0; k < 15; ++k) model.sh_rest[g * 45 + c * 15 + k] = channel[g * 15 + k];
  }
  return model;
}

DeviceGaussians::Set DeviceGaussians::prepare_other(std::size_t count) {
  reserve(1 - current_, count);
  return {param_[1 - current_], m_[1 - current_], v_[1 - current_]};
}

void DeviceGaussians::flip(std::size_t count) {
  current_ = 1 - current_;
  count_ = count;
  accum_ = &accum_store_.at_least(*ctx_, std::max<std::size_t>(count_, 1) * 4);
  denom_ = &denom_store_.at_least(*ctx_, std::max<std::size_t>(count_, 1) * 4);
}

void DeviceGaussians::record_zero_state(gpu::Commands& cmd) const {
  for (int a = 0; a < kAttributes; ++a) {
    cmd.fill(*m_[current_][a], 0);
    cmd.fill(*v_[current_][a], 0);
  }
  record_zero_stats(cmd);
}

void DeviceGaussians::record_zero_stats(gpu::Commands& cmd) const {
  cmd.fill(*accum_, 0);
  cmd.fill(*denom_, 0);
}

std::vector<float> DeviceGaussians::download_state() const {
  std::vector<float> out(state_floats());
  float* at = out.data();
  auto take = [&](const gpu::Buffer& b, std::size_t floats) {
    b.download(at, floats * sizeof(float));
    at += floats;
  };
  for (int a = 0; a < kAttributes; ++a) {
    take(*m_[current_][a], count_ * kAttributeFloats[a]);
    take(*v_[current_][a], count_ * kAttributeFloats[a]);
  }
  take(*accum_, count_);
  take(*denom_, count_);
  return out;
}

void DeviceGaussians::upload_state(const std::vector<float>& state) {
  if (state.size() != state_floats())
    throw Error("optimiser state of " + std::to_string(state.size()) + " floats does not fit a model of " +
                std::to_string(count_) + " Gaussians");
  const float* at = state.data();
  auto put = [&](const gpu::Buffer& b, std::size_t floats) {
    b.upload(at, floats * sizeof(float));
    at += floats;
  };
  for (int a = 0; a < kAttributes; ++a) {
    put(*m_[current_][a], count_ * kAttributeFloats[a]);
    put(*v_[current_][a], count_ * kAttributeFloats[a]);
  }
  put(*accum_, count_);
  put(*denom_, count_);
}

}  // namespace splatpose::train
