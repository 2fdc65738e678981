#pragma once
// A Gaussian model on the device, structure of arrays, one buffer per attribute (the
// higher SH bands split by colour channel so 2 M Gaussians fit a 128 MiB binding).
// Buffers grow on demand and are reused when a smaller or equal model is uploaded.
#include <array>

#include "engine/buffer.hpp"
#include "splat/model.hpp"

namespace splatpose::render {

class DeviceModel {
 public:
  explicit DeviceModel(const gpu::Context& ctx);

  void upload(const splat::GaussianModel& model);
  std::size_t size() const { return count_; }
  int sh_degree() const { return sh_degree_; }
  // Device bytes per Gaussian of the model itself (all SH bands are always stored).
  static constexpr std::size_t kBytesPerGaussian = (3 + 3 + 4 + 1 + 3 + 45) * sizeof(float);

  enum Attribute { kPositions, kLogScales, kRotations, kOpacity, kShDc, kShRestR, kShRestG, kShRestB, kAttributes };
  const gpu::Buffer& buffer(Attribute a) const { return *current_[a]; }

 private:
  std::size_t count_ = 0;
  int sh_degree_ = 0;
  std::vector<gpu::ScratchBuffer> storage_;
  std::array<const gpu::Buffer*, kAttributes> current_{};
};

}  // namespace splatpose::render
