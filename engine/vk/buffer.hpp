#pragma once
// A storage buffer on the device. Host transfers map the memory directly when the device
// memory is host-visible and coherent (lavapipe, integrated GPUs) and go through a staging
// buffer otherwise (discrete GPUs), so callers never care which.
#include <cstddef>
#include <span>
#include <string>
#include <vector>

#include "engine/vk/context.hpp"

namespace splatpose::gpu {

struct BufferOptions {
  bool force_staging = false;  // tests use it to cover the discrete-GPU path on lavapipe
};

class Buffer {
 public:
  Buffer(const Context& context, std::size_t bytes, std::string label, BufferOptions options = {});
  Buffer(Buffer&&) noexcept = default;
  Buffer& operator=(Buffer&&) noexcept = default;

  std::size_t size() const { return size_; }
  const std::string& label() const { return label_; }
  vk::Buffer handle() const { return *buffer_; }
  bool host_mapped() const { return mapped_ != nullptr; }

  // const: the C++ object does not change, the device memory does (as with dispatches).
  void upload(const void* data, std::size_t bytes, std::size_t offset = 0) const;
  void download(void* data, std::size_t bytes, std::size_t offset = 0) const;

  template <class T>
  void upload(std::span<const T> values, std::size_t offset = 0) const {
    upload(values.data(), values.size_bytes(), offset);
  }
  template <class T>
  void upload(const std::vector<T>& values, std::size_t offset = 0) const {
    upload(values.data(), values.size() * sizeof(T), offset);
  }
  template <class T>
  std::vector<T> download(std::size_t count, std::size_t offset = 0) const {
    std::vector<T> out(count);
    download(out.data(), count * sizeof(T), offset);
    return out;
  }

 private:
  void check_range(std::size_t bytes, std::size_t offset, const char* what) const;

  const Context* context_;
  std::size_t size_ = 0;
  std::string label_;
  vk::raii::Buffer buffer_{nullptr};
  vk::raii::DeviceMemory memory_{nullptr};
  void* mapped_ = nullptr;
};

// A buffer that grows on demand (by at least half, so repeated growth stays cheap). A
// buffer it outgrows stays alive until the object dies, because work recorded earlier
// in the same submission may still refer to it.
class ScratchBuffer {
 public:
  ScratchBuffer(const Context& ctx, std::string label) : ctx_(&ctx), label_(std::move(label)) {}
  const Buffer& at_least(std::size_t bytes);

 private:
  const Context* ctx_;
  std::string label_;
  std::vector<Buffer> buffers_;  // last one is current
};

}  // namespace splatpose::gpu
