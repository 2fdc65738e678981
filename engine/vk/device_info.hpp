#pragma once
// What the engine knows about a Vulkan device: the capability probe. Kernels read these
// facts instead of assuming them (subgroup size, float atomics, limits, memory types).
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

namespace splatpose::gpu {

enum class DeviceType { discrete, integrated, virtual_gpu, cpu, other };
const char* to_string(DeviceType type);

struct MemoryTypeInfo {
  std::uint32_t heap = 0;
  std::uint64_t heap_bytes = 0;
  bool device_local = false, host_visible = false, host_coherent = false, host_cached = false;
};

struct DeviceInfo {
  std::uint32_t index = 0;  // position in the loader's enumeration order (--device N)
  std::string name;
  DeviceType type = DeviceType::other;
  std::uint32_t vendor_id = 0, device_id = 0;
  std::string api_version, driver_name, driver_info;

  std::uint32_t subgroup_size = 0;
  bool subgroup_vote = false, subgroup_arithmetic = false, subgroup_ballot = false, subgroup_shuffle = false;

  bool float_atomic_add_buffer = false;  // VK_EXT_shader_atomic_float shaderBufferFloat32AtomicAdd
  bool float_atomic_add_shared = false;  // shaderSharedFloat32AtomicAdd
  bool int64 = false;                    // shaderInt64
  bool int64_atomics_buffer = false;     // shaderBufferInt64Atomics (Vulkan 1.2)
  bool core_features_only = false;       // the probe's optional features masked (ContextOptions)

  std::uint64_t max_storage_buffer_range = 0;
  std::uint32_t max_uniform_buffer_range = 0;        // 64 KiB on most devices
  std::uint64_t min_uniform_buffer_offset_alignment = 0;
  std::uint32_t max_texel_buffer_elements = 0;         // 65536 guaranteed, 2^27 on lavapipe
  std::uint64_t min_texel_buffer_offset_alignment = 0;
  std::uint64_t max_memory_allocation_size = 0;
  std::uint32_t max_shared_memory_bytes = 0;
  std::uint32_t max_workgroup_invocations = 0;
  std::uint32_t max_workgroup_count[3] = {0, 0, 0};
  std::uint32_t max_push_constant_bytes = 0;

  bool timestamps = false;          // compute queue has timestamp bits
  double timestamp_period_ns = 0;

  std::vector<MemoryTypeInfo> memory_types;
  // True when one memory type is device-local and host-visible+coherent: buffers are then
  // mapped directly and no staging copy is needed (lavapipe, integrated GPUs, ReBAR).
  bool unified_memory = false;

  // Whether kernels that have a texel-read twin take it by default: on CPU drivers a
  // texel fetch is one gather, a storage-buffer load a loop over the SIMD lanes (lavapipe,
  // render/README.md); GPUs keep storage buffers. Each user still checks fits_texel_view().
  bool prefers_texel_reads() const { return type == DeviceType::cpu; }
  // Whether a texel view of `texels` elements is within maxTexelBufferElements.
  bool fits_texel_view(std::uint64_t texels) const { return texels <= max_texel_buffer_elements; }
};

// `info` as a device without any optional feature the kernels probe for would report it
// (limits, memory types and the subgroup size stay: they are not optional).
DeviceInfo without_optional_features(DeviceInfo info);

nlohmann::json to_json(const DeviceInfo& info);
std::string describe(const DeviceInfo& info);  // multi-line, human readable

// Lists every Vulkan device the loader reports, without creating logical devices.
// Throws Error with install advice when no loader, driver or device is present.
std::vector<DeviceInfo> enumerate_devices();

// Picks a device: "" = best by type (discrete > integrated > virtual > CPU), a number =
// enumeration index, anything else = case-insensitive substring of the device name.
const DeviceInfo& select_device(const std::vector<DeviceInfo>& devices, const std::string& wanted);

}  // namespace splatpose::gpu
