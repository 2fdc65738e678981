#pragma once
// Internal to engine/: instance creation and the per-device capability probe.
#include "engine/vk/device_info.hpp"
#include "engine/vk/vk.hpp"

namespace splatpose::gpu {

vk::raii::Instance create_instance(const vk::raii::Context& context, bool validation);
DeviceInfo probe_device(const vk::raii::PhysicalDevice& device, std::uint32_t index);
// Queue family with compute support (a compute-only family is preferred: fewer stalls).
std::uint32_t compute_queue_family(const vk::raii::PhysicalDevice& device);
bool has_device_extension(const vk::raii::PhysicalDevice& device, const char* name);

}  // namespace splatpose::gpu
