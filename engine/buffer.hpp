#pragma once
// A storage buffer on the device. Host transfers map the memory directly when the device
// memory is host-visible and coherent (lavapipe, integrated GPUs) and go through a staging
// buffer otherwise (discrete GPUs), so callers never care which.
#include <cstddef>
#include <span>
#include <string>
#include <vector>

#include "engine/context.hpp"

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

  void upload(const void* data, std::size_t bytes, std::size_t offset = 0);
  void download(void* data, std::size_t bytes, std::size_t offset = 0) const;

  template <class T>
  void upload(std::span<const T> values, std::size_t offset = 0) {
    upload(values.data(), values.size_bytes(), offset);
  }
  template <class T>
  void upload(const std::vector<T>& values, std::size_t offset = 0) {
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

}  // namespace splatpose::gpu
