#pragma once
// One Vulkan device opened for compute: instance, device, queue, command pool, and the
// validation-layer messages when validation is on. Everything else in engine/ borrows it.
#include <filesystem>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "engine/vk/device_info.hpp"
#include "engine/vk/pipeline_cache.hpp"
#include "engine/vk/vk.hpp"

namespace splatpose::gpu {

struct ContextOptions {
  std::string device;       // see select_device()
  bool validation = false;  // VK_LAYER_KHRONOS_validation; messages are collected, not printed
  // Report and enable none of the optional features the kernels probe for (subgroup vote,
  // arithmetic, ballot and shuffle; float atomics; 64-bit integers and their atomics), as
  // on a minimal Vulkan 1.1 device. Every choice then takes its fallback: tests run the
  // fallbacks on a device that has everything, and a user can rule out a driver's
  // optional path (`splatpose --core-features`).
  bool core_features_only = false;
  // Where compiled pipelines persist between runs (pipeline_cache.hpp); empty: in memory only.
  std::filesystem::path pipeline_cache_dir = default_pipeline_cache_dir();
};

class Context {
 public:
  explicit Context(const ContextOptions& options = {});
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  const DeviceInfo& info() const { return info_; }
  bool validation_enabled() const { return validation_; }
  // Validation warnings and errors since the last call (tests fail on any).
  std::vector<std::string> take_validation_messages();

  const vk::raii::Device& device() const { return device_; }
  const vk::raii::PhysicalDevice& physical_device() const { return physical_device_; }
  const vk::raii::Queue& queue() const { return queue_; }
  std::uint32_t queue_family() const { return queue_family_; }
  const vk::raii::CommandPool& command_pool() const { return command_pool_; }
  // Every kernel's pipeline is created through this; saved to disk when the context ends.
  const PipelineCache& pipeline_cache() const { return *pipeline_cache_; }

  // Records `record` into a one-time command buffer, submits it and waits.
  void run_now(const std::function<void(const vk::raii::CommandBuffer&)>& record) const;

  // Memory type index for `required` bits preferring `preferred` flags; throws if none.
  std::uint32_t memory_type(std::uint32_t type_bits, vk::MemoryPropertyFlags required,
                            vk::MemoryPropertyFlags preferred) const;

 private:
  static VKAPI_ATTR VkBool32 VKAPI_CALL on_message(VkDebugUtilsMessageSeverityFlagBitsEXT severity,
                                                   VkDebugUtilsMessageTypeFlagsEXT types,
                                                   const VkDebugUtilsMessengerCallbackDataEXT* data,
                                                   void* user);

  DeviceInfo info_;
  bool validation_ = false;
  std::mutex messages_mutex_;
  std::vector<std::string> messages_;

  vk::raii::Context vk_context_;
  vk::raii::Instance instance_{nullptr};
  vk::raii::DebugUtilsMessengerEXT messenger_{nullptr};
  vk::raii::PhysicalDevice physical_device_{nullptr};
  vk::raii::Device device_{nullptr};
  vk::raii::Queue queue_{nullptr};
  std::uint32_t queue_family_ = 0;
  vk::raii::CommandPool command_pool_{nullptr};
  std::optional<PipelineCache> pipeline_cache_;
};

}  // namespace splatpose::gpu
