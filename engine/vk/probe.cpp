#include "engine/vk/probe.hpp"

#include <cstring>
#include <optional>

#include "engine/core/error.hpp"

namespace splatpose::gpu {

static std::string version_string(std::uint32_t v) {
  return std::to_string(VK_API_VERSION_MAJOR(v)) + "." + std::to_string(VK_API_VERSION_MINOR(v)) + "." +
         std::to_string(VK_API_VERSION_PATCH(v));
}

vk::raii::Instance create_instance(const vk::raii::Context& context, bool validation) {
  std::uint32_t loader_version = VK_API_VERSION_1_0;
  try {
    loader_version = context.enumerateInstanceVersion();
  } catch (const vk::SystemError&) {
  }
  if (loader_version < VK_API_VERSION_1_1)
    throw Error("the Vulkan loader supports only Vulkan " + version_string(loader_version) + "; splatpose needs 1.1");
  vk::ApplicationInfo app("splatpose", 1, "splatpose", 1, std::min<std::uint32_t>(loader_version, VK_API_VERSION_1_3));

  std::vector<const char*> layers, extensions;
  if (validation) {
    bool found = false;
    for (const vk::LayerProperties& l : context.enumerateInstanceLayerProperties())
      found |= std::strcmp(l.layerName, "VK_LAYER_KHRONOS_validation") == 0;
    if (!found) throw Error("the Vulkan validation layer is not installed (apt-get install vulkan-validationlayers)");
    layers.push_back("VK_LAYER_KHRONOS_validation");
    extensions.push_back(VK_EXT_DEBUG_UTILS_EXTENSION_NAME);
  }
  vk::InstanceCreateInfo info({}, &app, layers, extensions);
  try {
    return vk::raii::Instance(context, info);
  } catch (const vk::IncompatibleDriverError&) {
    throw Error("no Vulkan driver found (install a Vulkan driver; for the CPU driver lavapipe: apt-get install mesa-vulkan-drivers)");
  } catch (const vk::SystemError& e) {
    throw Error(std::string("cannot create a Vulkan instance: ") + e.what());
  }
}

bool has_device_extension(const vk::raii::PhysicalDevice& device, const char* name) {
  for (const vk::ExtensionProperties& e : device.enumerateDeviceExtensionProperties())
    if (std::strcmp(e.extensionName, name) == 0) return true;
  return false;
}

std::uint32_t compute_queue_family(const vk::raii::PhysicalDevice& device) {
  auto families = device.getQueueFamilyProperties();
  std::optional<std::uint32_t> any;
  for (std::uint32_t i = 0; i < families.size(); ++i) {
    const auto flags = families[i].queueFlags;
    if (!(flags & vk::QueueFlagBits::eCompute)) continue;
    if (!(flags & vk::QueueFlagBits::eGraphics)) return i;
    if (!any) any = i;
  }
  if (!any) throw Error("the Vulkan device has no compute queue");
  return *any;
}

DeviceInfo probe_device(const vk::raii::PhysicalDevice& device, std::uint32_t index) {
  DeviceInfo d;
  d.index = index;
  vk::PhysicalDeviceSubgroupProperties subgroup;
  vk::PhysicalDeviceDriverProperties driver;
  vk::PhysicalDeviceProperties2 props2;
  props2.pNext = &subgroup;
  const bool has_driver_props = has_device_extension(device, VK_KHR_DRIVER_PROPERTIES_EXTENSION_NAME) ||
                                device.getProperties().apiVersion >= VK_API_VERSION_1_2;
  if (has_driver_props) subgroup.pNext = &driver;
  device.getDispatcher()->vkGetPhysicalDeviceProperties2(*device, reinterpret_cast<VkPhysicalDeviceProperties2*>(&props2));
  const vk::PhysicalDeviceProperties& p = props2.properties;

  d.name = p.deviceName.data();
  switch (p.deviceType) {
    case vk::PhysicalDeviceType::eDiscreteGpu: d.type = DeviceType::discrete; break;
    case vk::PhysicalDeviceType::eIntegratedGpu: d.type = DeviceType::integrated; break;
    case vk::PhysicalDeviceType::eVirtualGpu: d.type = DeviceType::virtual_gpu; break;
    case vk::PhysicalDeviceType::eCpu: d.type = DeviceType::cpu; break;
    default: d.type = DeviceType::other;
  }
  d.vendor_id = p.vendorID;
  d.device_id = p.deviceID;
  d.api_version = version_string(p.apiVersion);
  if (has_driver_props) {
    d.driver_name = driver.driverName.data();
    d.driver_info = driver.driverInfo.data();
  }
  d.subgroup_size = subgroup.subgroupSize;
  const bool compute_ops = bool(subgroup.supportedStages & vk::ShaderStageFlagBits::eCompute);
  d.subgroup_arithmetic = compute_ops && bool(subgroup.supportedOperations & vk::SubgroupFeatureFlagBits::eArithmetic);
  d.subgroup_ballot = compute_ops && bool(subgroup.supportedOperations & vk::SubgroupFeatureFlagBits::eBallot);
  d.subgroup_vote = compute_ops && bool(subgroup.supportedOperations & vk::SubgroupFeatureFlagBits::eVote);
  d.subgroup_shuffle = compute_ops && bool(subgroup.supportedOperations & vk::SubgroupFeatureFlagBits::eShuffle);

  // Feature structs are chained only where the device declares them.
  vk::PhysicalDeviceShaderAtomicFloatFeaturesEXT atomic_float;
  vk::PhysicalDeviceVulkan12Features v12;
  vk::PhysicalDeviceFeatures2 features2;
  void** next = &features2.pNext;
  if (has_device_extension(device, VK_EXT_SHADER_ATOMIC_FLOAT_EXTENSION_NAME)) {
    *next = &atomic_float;
    next = &atomic_float.pNext;
  }
  if (p.apiVersion >= VK_API_VERSION_1_2) *next = &v12;
  device.getDispatcher()->vkGetPhysicalDeviceFeatures2(*device, reinterpret_cast<VkPhysicalDeviceFeatures2*>(&features2));
  d.float_atomic_add_buffer = atomic_float.shaderBufferFloat32AtomicAdd;
  d.float_atomic_add_shared = atomic_float.shaderSharedFloat32AtomicAdd;
  d.int64 = features2.features.shaderInt64;
  d.int64_atomics_buffer = p.apiVersion >= VK_API_VERSION_1_2 && v12.shaderBufferInt64Atomics;

  d.max_storage_buffer_range = p.limits.maxStorageBufferRange;
  d.max_uniform_buffer_range = p.limits.maxUniformBufferRange;
  d.min_uniform_buffer_offset_alignment = p.limits.minUniformBufferOffsetAlignment;
  d.max_texel_buffer_elements = p.limits.maxTexelBufferElements;
  d.min_texel_buffer_offset_alignment = p.limits.minTexelBufferOffsetAlignment;
  vk::PhysicalDeviceMaintenance3Properties m3;
  vk::PhysicalDeviceProperties2 props_m3;
  props_m3.pNext = &m3;
  device.getDispatcher()->vkGetPhysicalDeviceProperties2(*device, reinterpret_cast<VkPhysicalDeviceProperties2*>(&props_m3));
  d.max_memory_allocation_size = m3.maxMemoryAllocationSize;
  d.max_shared_memory_bytes = p.limits.maxComputeSharedMemorySize;
  d.max_workgroup_invocations = p.limits.maxComputeWorkGroupInvocations;
  for (int i = 0; i < 3; ++i) d.max_workgroup_count[i] = p.limits.maxComputeWorkGroupCount[i];
  d.max_push_constant_bytes = p.limits.maxPushConstantsSize;

  auto families = device.getQueueFamilyProperties();
  std::uint32_t family = compute_queue_family(device);
  d.timestamps = families[family].timestampValidBits > 0 && p.limits.timestampPeriod > 0;
  d.timestamp_period_ns = p.limits.timestampPeriod;

  vk::PhysicalDeviceMemoryProperties mem = device.getMemoryProperties();
  for (std::uint32_t i = 0; i < mem.memoryTypeCount; ++i) {
    const auto f = mem.memoryTypes[i].propertyFlags;
    MemoryTypeInfo m;
    m.heap = mem.memoryTypes[i].heapIndex;
    m.heap_bytes = mem.memoryHeaps[m.heap].size;
    m.device_local = bool(f & vk::MemoryPropertyFlagBits::eDeviceLocal);
    m.host_visible = bool(f & vk::MemoryPropertyFlagBits::eHostVisible);
    m.host_coherent = bool(f & vk::MemoryPropertyFlagBits::eHostCoherent);
    m.host_cached = bool(f & vk::MemoryPropertyFlagBits::eHostCached);
    d.unified_memory |= m.device_local && m.host_visible && m.host_coherent;
    d.memory_types.push_back(m);
  }
  return d;
}

}  // namespace splatpose::gpu
