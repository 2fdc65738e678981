#include "engine/vk/context.hpp"

#include <spdlog/spdlog.h>

#include "engine/core/error.hpp"
#include "engine/vk/probe.hpp"

#if defined(__SANITIZE_ADDRESS__)
#include <dlfcn.h>

#include <cstdlib>
#include <sstream>
#include <string>
#endif

namespace splatpose::gpu {

#if defined(__SANITIZE_ADDRESS__)
// AddressSanitizer builds only. LeakSanitizer reports at exit, after the Vulkan loader
// has unloaded the driver, and cannot name the frames of an unloaded library, so the
// driver's own lifetime allocations would escape the suppressions (ci/lsan.supp). The
// libraries in SPLATPOSE_PIN_LIBRARIES (':'-separated paths) are opened once with
// RTLD_NODELETE, which keeps them mapped until the process ends.
static const bool pinned_libraries = [] {
  const char* list = std::getenv("SPLATPOSE_PIN_LIBRARIES");
  std::stringstream paths(list ? list : "");
  for (std::string path; std::getline(paths, path, ':');)
    if (!path.empty()) dlopen(path.c_str(), RTLD_NOW | RTLD_NODELETE);
  return true;
}();
#endif

VKAPI_ATTR VkBool32 VKAPI_CALL Context::on_message(VkDebugUtilsMessageSeverityFlagBitsEXT severity,
                                                   VkDebugUtilsMessageTypeFlagsEXT,
                                                   const VkDebugUtilsMessengerCallbackDataEXT* data, void* user) {
  auto* self = static_cast<Context*>(user);
  std::string text = std::string(severity >= VK_DEBUG_UTILS_MESSAGE_SEVERITY_ERROR_BIT_EXT ? "error: " : "warning: ") +
                     (data && data->pMessage ? data->pMessage : "");
  std::lock_guard lock(self->messages_mutex_);
  self->messages_.push_back(std::move(text));
  return VK_FALSE;
}

std::vector<std::string> Context::take_validation_messages() {
  std::lock_guard lock(messages_mutex_);
  return std::exchange(messages_, {});
}

Context::Context(const ContextOptions& options) : validation_(options.validation) {
  instance_ = create_instance(vk_context_, validation_);
  if (validation_) {
    vk::DebugUtilsMessengerCreateInfoEXT info(
        {}, vk::DebugUtilsMessageSeverityFlagBitsEXT::eWarning | vk::DebugUtilsMessageSeverityFlagBitsEXT::eError,
        vk::DebugUtilsMessageTypeFlagBitsEXT::eGeneral | vk::DebugUtilsMessageTypeFlagBitsEXT::eValidation |
            vk::DebugUtilsMessageTypeFlagBitsEXT::ePerformance,
        &Context::on_message, this);
    messenger_ = vk::raii::DebugUtilsMessengerEXT(instance_, info);
  }

  vk::raii::PhysicalDevices devices(instance_);
  std::vector<DeviceInfo> infos;
  for (std::uint32_t i = 0; i < devices.size(); ++i) infos.push_back(probe_device(devices[i], i));
  if (infos.empty())
    throw Error("no Vulkan device found (install a Vulkan driver; for the CPU driver lavapipe: apt-get install mesa-vulkan-drivers)");
  info_ = select_device(infos, options.device);
  if (options.core_features_only) info_ = without_optional_features(info_);
  physical_device_ = std::move(devices[info_.index]);
  if (VK_API_VERSION_MINOR(physical_device_.getProperties().apiVersion) < 1 &&
      VK_API_VERSION_MAJOR(physical_device_.getProperties().apiVersion) == 1)
    throw Error(info_.name + ": Vulkan 1.1 is required, the device offers " + info_.api_version);

  // Enable exactly the optional features the probe found; kernels pick variants from info().
  vk::PhysicalDeviceFeatures2 features;
  features.features.shaderInt64 = info_.int64;
  vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT atomic_float;
  atomic_float.shaderBufferFloat32AtomicAdd = info_.float_atomic_add_buffer;
  atomic_float.shaderSharedFloat32AtomicAdd = info_.float_atomic_add_shared;
  vk::PhysicalDeviceVulkan12Features v12;
  v12.shaderBufferInt64Atomics = info_.int64_atomics_buffer;
  std::vector<const char*> extensions;
  void** next = &features.pNext;
  if (has_device_extension(physical_device_, VK_EXT_SHADER_ATOMIC_FLOAT_EXTENSION_NAME)) {
    extensions.push_back(VK_EXT_SHADER_ATOMIC_FLOAT_EXTENSION_NAME);
    *next = &atomic_float;
    next = &atomic_float.pNext;
  }
  if (physical_device_.getProperties().apiVersion >= VK_API_VERSION_1_2) *next = &v12;

  queue_family_ = compute_queue_family(physical_device_);
  float priority = 1.0f;
  vk::DeviceQueueCreateInfo queue_info({}, queue_family_, 1, &priority);
  vk::DeviceCreateInfo device_info({}, queue_info, {}, extensions, nullptr);
  device_info.pNext = &features;
  try {
    device_ = vk::raii::Device(physical_device_, device_info);
  } catch (const vk::SystemError& e) {
    throw Error(info_.name + ": cannot create a Vulkan device: " + e.what());
  }
  queue_ = vk::raii::Queue(device_, queue_family_, 0);
  command_pool_ = vk::raii::CommandPool(
      device_, vk::CommandPoolCreateInfo(vk::CommandPoolCreateFlagBits::eResetCommandBuffer, queue_family_));
  pipeline_cache_.emplace(device_, physical_device_.getProperties(), options.pipeline_cache_dir);
  spdlog::debug("Vulkan device: {}; pipeline cache {} ({} bytes loaded)", info_.name,
                pipeline_cache_->path().empty() ? std::string("in memory") : pipeline_cache_->path().string(),
                pipeline_cache_->loaded_bytes());
}

Context::~Context() {
  if (*device_) device_.waitIdle();
  if (pipeline_cache_) pipeline_cache_->save();
}

void Context::run_now(const std::function<void(const vk::raii::CommandBuffer&)>& record) const {
  vk::raii::CommandBuffers buffers(device_, vk::CommandBufferAllocateInfo(*command_pool_, vk::CommandBufferLevel::ePrimary, 1));
  const vk::raii::CommandBuffer& cmd = buffers[0];
  cmd.begin(vk::CommandBufferBeginInfo(vk::CommandBufferUsageFlagBits::eOneTimeSubmit));
  record(cmd);
  cmd.end();
  vk::raii::Fence fence(device_, vk::FenceCreateInfo());
  vk::CommandBuffer raw = *cmd;
  queue_.submit(vk::SubmitInfo({}, {}, raw), *fence);
  if (device_.waitForFences(*fence, VK_TRUE, UINT64_MAX) != vk::Result::eSuccess)
    throw Error("Vulkan: waiting for a transfer failed");
}

std::uint32_t Context::memory_type(std::uint32_t type_bits, vk::MemoryPropertyFlags required,
                                   vk::MemoryPropertyFlags preferred) const {
  vk::PhysicalDeviceMemoryProperties mem = physical_device_.getMemoryProperties();
  for (vk::MemoryPropertyFlags want : {required | preferred, required})
    for (std::uint32_t i = 0; i < mem.memoryTypeCount; ++i)
      if ((type_bits & (1u << i)) && (mem.memoryTypes[i].propertyFlags & want) == want) return i;
  throw Error(info_.name + ": no suitable Vulkan memory type");
}

}  // namespace splatpose::gpu
