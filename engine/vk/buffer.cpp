#include "engine/vk/buffer.hpp"

#include <algorithm>
#include <cstring>

#include "engine/core/error.hpp"

namespace splatpose::gpu {

static std::string mib(std::size_t bytes) { return std::to_string((bytes + (1u << 20) - 1) >> 20) + " MiB"; }

// Creates a buffer + memory pair; throws Error naming `label` on any failure.
static void allocate(const Context& ctx, std::size_t bytes, vk::BufferUsageFlags usage, vk::MemoryPropertyFlags required,
                     vk::MemoryPropertyFlags preferred, const std::string& label, vk::raii::Buffer& buffer,
                     vk::raii::DeviceMemory& memory, vk::MemoryPropertyFlags& got) {
  try {
    buffer = vk::raii::Buffer(ctx.device(), vk::BufferCreateInfo({}, bytes, usage, vk::SharingMode::eExclusive));
    vk::MemoryRequirements req = buffer.getMemoryRequirements();
    std::uint32_t type = ctx.memory_type(req.memoryTypeBits, required, preferred);
    got = ctx.physical_device().getMemoryProperties().memoryTypes[type].propertyFlags;
    memory = vk::raii::DeviceMemory(ctx.device(), vk::MemoryAllocateInfo(req.size, type));
    buffer.bindMemory(*memory, 0);
  } catch (const vk::OutOfDeviceMemoryError&) {
    throw Error(label + ": out of device memory allocating " + mib(bytes));
  } catch (const vk::OutOfHostMemoryError&) {
    throw Error(label + ": out of host memory allocating " + mib(bytes));
  } catch (const vk::SystemError& e) {
    throw Error(label + ": cannot allocate " + mib(bytes) + " (" + e.what() + ")");
  }
}

Buffer::Buffer(const Context& context, std::size_t bytes, std::string label, BufferOptions options)
    : context_(&context), size_(bytes), label_(std::move(label)) {
  const DeviceInfo& info = context.info();
  if (bytes > info.max_storage_buffer_range)
    throw Error(label_ + ": " + mib(bytes) + " exceeds the device's storage-buffer range of " +
                mib(info.max_storage_buffer_range));
  if (bytes > info.max_memory_allocation_size)
    throw Error(label_ + ": " + mib(bytes) + " exceeds the device's largest allocation of " +
                mib(info.max_memory_allocation_size));
  const std::size_t alloc_bytes = std::max<std::size_t>(bytes, 16);  // Vulkan forbids size 0
  const auto usage = vk::BufferUsageFlagBits::eStorageBuffer | vk::BufferUsageFlagBits::eUniformBuffer |
                     vk::BufferUsageFlagBits::eUniformTexelBuffer | vk::BufferUsageFlagBits::eStorageTexelBuffer |
                     vk::BufferUsageFlagBits::eTransferSrc |
                     vk::BufferUsageFlagBits::eTransferDst;
  vk::MemoryPropertyFlags got;
  allocate(context, alloc_bytes, usage, vk::MemoryPropertyFlagBits::eDeviceLocal, {}, label_, buffer_, memory_, got);
  const auto host = vk::MemoryPropertyFlagBits::eHostVisible | vk::MemoryPropertyFlagBits::eHostCoherent;
  if ((got & host) == host && !options.force_staging) mapped_ = memory_.mapMemory(0, VK_WHOLE_SIZE);
}

void Buffer::check_range(std::size_t bytes, std::size_t offset, const char* what) const {
  if (offset > size_ || bytes > size_ - offset)
    throw Error(label_ + ": " + what + " of " + std::to_string(bytes) + " bytes at offset " + std::to_string(offset) +
                " overruns the buffer of " + std::to_string(size_) + " bytes");
}

// One-shot staging buffer in host-visible coherent memory.
struct Staging {
  vk::raii::Buffer buffer{nullptr};
  vk::raii::DeviceMemory memory{nullptr};
  void* ptr = nullptr;
  Staging(const Context& ctx, std::size_t bytes, const std::string& label) {
    vk::MemoryPropertyFlags got;
    allocate(ctx, bytes, vk::BufferUsageFlagBits::eTransferSrc | vk::BufferUsageFlagBits::eTransferDst,
             vk::MemoryPropertyFlagBits::eHostVisible | vk::MemoryPropertyFlagBits::eHostCoherent,
             vk::MemoryPropertyFlagBits::eHostCached, label + " (staging)", buffer, memory, got);
    ptr = memory.mapMemory(0, VK_WHOLE_SIZE);
  }
};

void Buffer::upload(const void* data, std::size_t bytes, std::size_t offset) const {
  check_range(bytes, offset, "upload");
  if (bytes == 0) return;
  if (mapped_) {
    std::memcpy(static_cast<char*>(mapped_) + offset, data, bytes);
    return;
  }
  Staging staging(*context_, bytes, label_);
  std::memcpy(staging.ptr, data, bytes);
  context_->run_now([&](const vk::raii::CommandBuffer& cmd) {
    cmd.copyBuffer(*staging.buffer, *buffer_, vk::BufferCopy(0, offset, bytes));
  });
}

void Buffer::download(void* data, std::size_t bytes, std::size_t offset) const {
  check_range(bytes, offset, "download");
  if (bytes == 0) return;
  if (mapped_) {
    std::memcpy(data, static_cast<const char*>(mapped_) + offset, bytes);
    return;
  }
  Staging staging(*context_, bytes, label_);
  context_->run_now([&](const vk::raii::CommandBuffer& cmd) {
    cmd.copyBuffer(*buffer_, *staging.buffer, vk::BufferCopy(offset, 0, bytes));
    vk::MemoryBarrier to_host(vk::AccessFlagBits::eTransferWrite, vk::AccessFlagBits::eHostRead);
    cmd.pipelineBarrier(vk::PipelineStageFlagBits::eTransfer, vk::PipelineStageFlagBits::eHost, {}, to_host, {}, {});
  });
  std::memcpy(data, staging.ptr, bytes);
}

const Buffer& ScratchBuffer::at_least(std::size_t bytes) {
  if (buffers_.empty() || buffers_.back().size() < bytes) {
    std::size_t grow = buffers_.empty() ? bytes : std::max(bytes, buffers_.back().size() + buffers_.back().size() / 2);
    grow = std::min<std::size_t>(grow, ctx_->info().max_storage_buffer_range);
    buffers_.emplace_back(*ctx_, std::max(grow, bytes), label_);
  }
  return buffers_.back();
}

}  // namespace splatpose::gpu
