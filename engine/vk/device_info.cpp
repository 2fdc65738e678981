#include "engine/vk/device_info.hpp"

#include <algorithm>
#include <nlohmann/json.hpp>
#include <sstream>

#include "engine/core/error.hpp"
#include "engine/vk/probe.hpp"
#include "engine/vk/vk.hpp"

namespace splatpose::gpu {

const char* to_string(DeviceType type) {
  switch (type) {
    case DeviceType::discrete: return "discrete";
    case DeviceType::integrated: return "integrated";
    case DeviceType::virtual_gpu: return "virtual";
    case DeviceType::cpu: return "cpu";
    default: return "other";
  }
}

DeviceInfo without_optional_features(DeviceInfo info) {
  info.subgroup_vote = info.subgroup_arithmetic = info.subgroup_ballot = info.subgroup_shuffle = false;
  info.float_atomic_add_buffer = info.float_atomic_add_shared = false;
  info.int64 = info.int64_atomics_buffer = false;
  info.core_features_only = true;
  return info;
}

nlohmann::json to_json(const DeviceInfo& d) {
  nlohmann::json memory = nlohmann::json::array();
  for (const MemoryTypeInfo& m : d.memory_types)
    memory.push_back({{"heap", m.heap}, {"heap_bytes", m.heap_bytes}, {"device_local", m.device_local},
                      {"host_visible", m.host_visible}, {"host_coherent", m.host_coherent},
                      {"host_cached", m.host_cached}});
  return {
      {"index", d.index},
      {"name", d.name},
      {"type", to_string(d.type)},
      {"vendor_id", d.vendor_id},
      {"device_id", d.device_id},
      {"api_version", d.api_version},
      {"driver", d.driver_name},
      {"driver_info", d.driver_info},
      {"subgroup_size", d.subgroup_size},
      {"subgroup_ops", {{"vote", d.subgroup_vote}, {"arithmetic", d.subgroup_arithmetic}, {"ballot", d.subgroup_ballot}, {"shuffle", d.subgroup_shuffle}}},
      {"float_atomics", {{"buffer_add_f32", d.float_atomic_add_buffer}, {"shared_add_f32", d.float_atomic_add_shared}}},
      {"int64", d.int64},
      {"int64_atomics_buffer", d.int64_atomics_buffer},
      {"core_features_only", d.core_features_only},
      {"max_storage_buffer_range", d.max_storage_buffer_range},
      {"max_memory_allocation_size", d.max_memory_allocation_size},
      {"max_shared_memory_bytes", d.max_shared_memory_bytes},
      {"max_workgroup_invocations", d.max_workgroup_invocations},
      {"max_workgroup_count", {d.max_workgroup_count[0], d.max_workgroup_count[1], d.max_workgroup_count[2]}},
      {"max_push_constant_bytes", d.max_push_constant_bytes},
      {"timestamps", d.timestamps},
      {"timestamp_period_ns", d.timestamp_period_ns},
      {"unified_memory", d.unified_memory},
      {"memory_types", memory},
  };
}

std::string describe(const DeviceInfo& d) {
  std::ostringstream s;
  auto yes = [](bool b) { return b ? "yes" : "no"; };
  s << "[" << d.index << "] " << d.name << " (" << to_string(d.type) << ", Vulkan " << d.api_version << ", "
    << d.driver_name << ")\n"
    << "    subgroup size " << d.subgroup_size << " (vote " << yes(d.subgroup_vote) << ", arithmetic " << yes(d.subgroup_arithmetic) << ", ballot "
    << yes(d.subgroup_ballot) << ", shuffle " << yes(d.subgroup_shuffle) << ")\n"
    << "    float32 atomic add: buffer " << yes(d.float_atomic_add_buffer) << ", shared "
    << yes(d.float_atomic_add_shared) << "; int64 " << yes(d.int64) << ", int64 buffer atomics "
    << yes(d.int64_atomics_buffer) << (d.core_features_only ? " (optional features masked: --core-features)" : "")
    << "\n"
    << "    max storage buffer range " << (d.max_storage_buffer_range >> 20) << " MiB, max allocation "
    << (d.max_memory_allocation_size >> 20) << " MiB, shared memory " << (d.max_shared_memory_bytes >> 10)
    << " KiB, workgroup invocations " << d.max_workgroup_invocations << "\n"
    << "    timestamps " << yes(d.timestamps) << " (period " << d.timestamp_period_ns << " ns), "
    << (d.unified_memory ? "unified device/host memory (no staging)" : "staging copies for host transfers") << "\n";
  return s.str();
}

std::vector<DeviceInfo> enumerate_devices() {
  vk::raii::Context context;
  vk::raii::Instance instance = create_instance(context, false);
  std::vector<DeviceInfo> out;
  vk::raii::PhysicalDevices devices(instance);
  for (std::uint32_t i = 0; i < devices.size(); ++i) out.push_back(probe_device(devices[i], i));
  if (out.empty())
    throw Error("no Vulkan device found (install a Vulkan driver; for the CPU driver lavapipe: apt-get install mesa-vulkan-drivers)");
  return out;
}

static int type_rank(DeviceType t) {
  switch (t) {
    case DeviceType::discrete: return 0;
    case DeviceType::integrated: return 1;
    case DeviceType::virtual_gpu: return 2;
    case DeviceType::cpu: return 3;
    default: return 4;
  }
}

const DeviceInfo& select_device(const std::vector<DeviceInfo>& devices, const std::string& wanted) {
  if (devices.empty()) throw Error("no Vulkan device found");
  if (wanted.empty()) {
    return *std::min_element(devices.begin(), devices.end(), [](const DeviceInfo& a, const DeviceInfo& b) {
      return std::make_pair(type_rank(a.type), a.index) < std::make_pair(type_rank(b.type), b.index);
    });
  }
  std::string names;
  for (const DeviceInfo& d : devices) names += (names.empty() ? "" : ", ") + std::to_string(d.index) + ": " + d.name;
  if (std::all_of(wanted.begin(), wanted.end(), ::isdigit)) {
    unsigned long n = std::stoul(wanted);
    if (n < devices.size()) return devices[n];
    throw Error("--device " + wanted + ": no such device (available: " + names + ")");
  }
  auto lower = [](std::string s) {
    std::transform(s.begin(), s.end(), s.begin(), ::tolower);
    return s;
  };
  for (const DeviceInfo& d : devices)
    if (lower(d.name).find(lower(wanted)) != std::string::npos) return d;
  throw Error("--device " + wanted + ": no device name contains it (available: " + names + ")");
}

}  // namespace splatpose::gpu
