#pragma once
// A Gaussian model on the device, structure of arrays, one buffer per attribute (the
// higher SH bands split by colour channel so 2 M Gaussians fit a 128 MiB binding).
// Buffers grow on demand and are reused when a smaller or equal model is uploaded.
#include <array>

#include "engine/vk/buffer.hpp"
#include "engine/vk/commands.hpp"
#include "engine/splat/model.hpp"

namespace splatpose::render {

class DeviceModel {
 public:
  enum Attribute { kPositions, kLogScales, kRotations, kOpacity, kShDc, kShRestR, kShRestG, kShRestB, kAttributes };
  // Floats per Gaussian in each attribute's buffer (SH rest: 15 per channel, always all
  // of degree 3, coefficient k at g * 15 + k - 1).
  static constexpr std::size_t kFloats[kAttributes] = {3, 3, 4, 1, 3, 15, 15, 15};
  // What each attribute is, for buffer labels and messages.
  static constexpr const char* kNames[kAttributes] = {"positions", "log-scales",    "rotations",       "opacity logits",
                                                      "SH DC",     "SH rest (red)", "SH rest (green)", "SH rest (blue)"};

  explicit DeviceModel(const gpu::Context& ctx);

  void upload(const splat::GaussianModel& model);
  // A view on buffers someone else owns (the trainer's parameters), laid out exactly as
  // upload() lays them out, holding at least `count` Gaussians; sh_degree = the active
  // degree to render with (0..3). Throws Error if a buffer is missing or too small. The
  // buffers must outlive their use here; upload() switches back to own storage.
  void bind_external(const std::array<const gpu::Buffer*, kAttributes>& buffers, std::size_t count, int sh_degree);

  std::size_t size() const { return count_; }
  int sh_degree() const { return sh_degree_; }
  // Device bytes per Gaussian of the model itself (all SH bands are always stored).
  static constexpr std::size_t kBytesPerGaussian = [] {
    std::size_t floats = 0;
    for (std::size_t f : kFloats) floats += f;
    return floats * sizeof(float);
  }();

  const gpu::Buffer& buffer(Attribute a) const { return *current_[a]; }
  // Exactly the size() Gaussians of an attribute (the buffer may be larger): a texel view
  // of it is what Renderer::takes_texel_reads() checked against the limit. size() > 0.
  gpu::Binding window(Attribute a) const {
    return gpu::Binding(buffer(a), 0, count_ * kFloats[a] * sizeof(float));
  }

 private:
  std::size_t count_ = 0;
  int sh_degree_ = 0;
  std::vector<gpu::ScratchBuffer> storage_;
  std::array<const gpu::Buffer*, kAttributes> current_{};
};

}  // namespace splatpose::render
