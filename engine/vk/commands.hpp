#pragma once
// Records many dispatches into one command buffer, submits once. A shader pass reads:
//   cmd.dispatch(kernel, {&in, &out}, push, groups);
// A full compute/transfer memory barrier follows every command, so passes may depend on
// any earlier pass; on the devices we target that costs far less than the dispatch itself.
#include <cstdint>
#include <initializer_list>
#include <string>
#include <utility>
#include <vector>

#include "engine/vk/buffer.hpp"
#include "engine/vk/kernel.hpp"

namespace splatpose::gpu {

struct Groups {
  std::uint32_t x = 1, y = 1, z = 1;
};

// Splits `count` workgroups over x and y so each stays within the device limit; kernels
// recover the linear index with linear_group() from shaders/include/common.glsl and must
// ignore indices >= count.
Groups groups_1d(std::uint64_t count, const DeviceInfo& info);
inline std::uint64_t ceil_div(std::uint64_t a, std::uint64_t b) { return (a + b - 1) / b; }

// One buffer binding of a dispatch: a whole buffer (implicit from a pointer), or a
// window of it, which a uniform-buffer binding needs (at most max_uniform_buffer_range).
// A texel or image binding (BindingKind::texel_*, image_*) views the window as whole
// texels of its format.
struct Binding {
  const Buffer* buffer = nullptr;
  std::size_t offset = 0, range = 0;  // range 0: to the end of the buffer
  Binding(const Buffer* b) : buffer(b) {}  // NOLINT: implicit, so {&a, &b} lists stay short
  Binding(const Buffer& b, std::size_t offset_bytes, std::size_t range_bytes)
      : buffer(&b), offset(offset_bytes), range(range_bytes) {}
};

struct StageTime {
  std::string name;
  double ms = 0;
};

class Commands {
 public:
  explicit Commands(const Context& context, std::uint32_t max_stages = 64);
  Commands(const Commands&) = delete;
  Commands& operator=(const Commands&) = delete;

  void dispatch(const Kernel& kernel, std::initializer_list<Binding> buffers, const void* push,
                std::size_t push_bytes, Groups groups);
  template <class Push>
  void dispatch(const Kernel& kernel, std::initializer_list<Binding> buffers, const Push& push, Groups groups) {
    dispatch(kernel, buffers, &push, sizeof(Push), groups);
  }

  void fill(const Buffer& buffer, std::uint32_t value);
  void copy(const Buffer& src, const Buffer& dst, std::size_t bytes, std::size_t src_offset = 0,
            std::size_t dst_offset = 0);

  // GPU timestamp: the time until the next stage() (or the end) is attributed to `name`.
  // No-op on devices without timestamps.
  void stage(const std::string& name);

  // Ends recording, submits, waits; then results are visible to Buffer::download().
  void submit_and_wait();
  // Per-stage GPU time of the last submission, repeated names summed, in first-seen order.
  std::vector<StageTime> stage_times() const { return times_; }
  // Descriptor pools the current recording has drawn sets from (tests: a pool is left
  // when any of its descriptor counts, not only its set count, would be overdrawn).
  std::size_t pools_in_use() const { return pools_used_; }


 private:
  vk::DescriptorSet allocate_set(const Kernel& kernel);
  void barrier();
  void begin_if_needed();

  const Context* ctx_;
  vk::raii::CommandBuffers buffers_{nullptr};
  vk::raii::Fence fence_{nullptr};
  std::vector<vk::raii::DescriptorPool> pools_;  // kept across submissions, reset after each
  std::size_t pools_used_ = 0;                     // by the current recording
  // What the sets allocated from pools_[pools_used_ - 1] took, against what a pool holds.
  struct PoolUse {
    std::uint32_t sets = 0, storage = 0, uniform = 0, texel = 0, image = 0;
  };
  PoolUse last_pool_use_;
  std::vector<vk::raii::BufferView> views_;        // texel-buffer views of the current recording
  vk::raii::QueryPool queries_{nullptr};
  std::uint32_t max_stages_;
  std::vector<std::string> stage_names_;
  std::vector<StageTime> times_;
  bool recording_ = false;
};

}  // namespace splatpose::gpu
