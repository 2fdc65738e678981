#pragma once
// The model being trained, on the device: the parameters in DeviceModel's layout (one
// buffer per attribute, SH rest split per channel), Adam's two moments per parameter and
// the densification statistics. Two sets of parameter/moment buffers: densification
// writes the survivors into the other set and flips, so the model never visits the host.
#include <array>
#include <cstddef>
#include <memory>
#include <string>

#include "engine/vk/commands.hpp"
#include "engine/render/device_model.hpp"
#include "engine/splat/model.hpp"

namespace splatpose::train {

using Attribute = render::DeviceModel::Attribute;
inline constexpr int kAttributes = render::DeviceModel::kAttributes;
// Floats per Gaussian of each attribute, in Attribute order.
inline constexpr const auto& kAttributeFloats = render::DeviceModel::kFloats;
inline const char* attribute_name(int a) { return render::DeviceModel::kNames[a]; }  // "positions", ...

class DeviceGaussians {
 public:
  explicit DeviceGaussians(const gpu::Context& ctx);

  // Parameters from `model`, moments and statistics zero. Uses model.sh_degree as the
  // active degree.
  void upload(const splat::GaussianModel& model);
  // The parameters as a host model with the active SH degree (rest coefficients above it
  // are kept in storage, as the renderers ignore them).
  splat::GaussianModel download() const;

  std::size_t size() const { return count_; }
  int sh_degree() const { return sh_degree_; }
  void set_sh_degree(int degree) { sh_degree_ = degree; }

  const gpu::Buffer& param(int a) const { return *param_[current_][a]; }
  const gpu::Buffer& m(int a) const { return *m_[current_][a]; }
  const gpu::Buffer& v(int a) const { return *v_[current_][a]; }
  std::array<const gpu::Buffer*, kAttributes> params() const { return param_[current_]; }
  const gpu::Buffer& grad_accum() const { return *accum_; }  // sum of |mean2d gradient| per Gaussian
  const gpu::Buffer& view_count() const { return *denom_; }  // views that drew it (float)

  // Densification: grows the other set to `count` Gaussians (its contents undefined),
  // returns its buffers; flip() makes it current with `count` Gaussians and resizes the
  // statistics (their contents undefined: the caller zeroes them).
  struct Set {
    std::array<const gpu::Buffer*, kAttributes> param, m, v;
  };
  Set prepare_other(std::size_t count);
  void flip(std::size_t count);
  // Zeroes every moment and statistic (recorded).
  void record_zero_state(gpu::Commands& cmd) const;
  void record_zero_stats(gpu::Commands& cmd) const;

  // Host copies of the optimiser state, for checkpoints: per attribute m then v, then the
  // statistics (accum, views). Sizes follow size().
  std::vector<float> download_state() const;
  void upload_state(const std::vector<float>& state);
  std::size_t state_floats() const { return kStateFloatsPerGaussian * count_; }
  static constexpr std::size_t kStateFloatsPerGaussian = [] {
    std::size_t per = 2;
    for (std::size_t f : render::DeviceModel::kFloats) per += 2 * f;
    return per;
  }();

 private:
  void reserve(int set, std::size_t count);

  const gpu::Context* ctx_;
  std::size_t count_ = 0;
  int sh_degree_ = 0;
  int current_ = 0;
  // A buffer replaced (contents lost) when it must grow; only between submissions, so
  // unlike gpu::ScratchBuffer it need not keep the old one alive.
  struct Growable {
    std::unique_ptr<gpu::Buffer> buffer;
    std::string label;
    const gpu::Buffer& at_least(const gpu::Context& ctx, std::size_t bytes);
  };
  std::array<std::array<Growable, kAttributes>, 2> param_store_, m_store_, v_store_;
  std::array<std::array<const gpu::Buffer*, kAttributes>, 2> param_{}, m_{}, v_{};
  Growable accum_store_, denom_store_;
  const gpu::Buffer* accum_ = nullptr;
  const gpu::Buffer* denom_ = nullptr;
};

}  // namespace splatpose::train
