#include "engine/vk/pipeline_cache.hpp"

#include <spdlog/spdlog.h>

#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <vector>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"

namespace splatpose::gpu {

namespace fs = std::filesystem;

fs::path default_pipeline_cache_dir() {
  if (const char* dir = std::getenv("SPLATPOSE_CACHE_DIR"); dir && *dir) return dir;
  if (const char* cache = std::getenv("XDG_CACHE_HOME"); cache && *cache) return fs::path(cache) / "splatpose";
  if (const char* home = std::getenv("HOME"); home && *home) return fs::path(home) / ".cache" / "splatpose";
  return {};
}

namespace {

constexpr std::size_t kMaxBytes = std::size_t(256) << 20;  // a larger file is not ours

std::vector<std::uint8_t> read_file(const fs::path& path) {
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  if (ec || size > kMaxBytes) return {};
  std::ifstream in(path, std::ios::binary);
  std::vector<std::uint8_t> bytes(size);
  if (!in.read(reinterpret_cast<char*>(bytes.data()), std::streamsize(size))) return {};
  return bytes;
}

}  // namespace

fs::path pipeline_cache_file(const fs::path& dir, const vk::PhysicalDeviceProperties& properties) {
  char uuid[2 * VK_UUID_SIZE + 1];
  for (std::size_t i = 0; i < VK_UUID_SIZE; ++i) std::snprintf(uuid + 2 * i, 3, "%02x", properties.pipelineCacheUUID[i]);
  char name[96];
  std::snprintf(name, sizeof name, "pipelines-%04x-%04x-%s.bin", properties.vendorID, properties.deviceID, uuid);
  return dir / name;
}

// The driver must reject data of another device or driver build, but a driver's check is
// not ours to rely on.
bool pipeline_cache_header_matches(const std::vector<std::uint8_t>& data, const vk::PhysicalDeviceProperties& p) {
  if (data.size() < 32) return false;
  std::uint32_t words[4];
  std::memcpy(words, data.data(), sizeof words);
  return words[0] >= 32 && words[0] <= data.size() && words[1] == VK_PIPELINE_CACHE_HEADER_VERSION_ONE &&
         words[2] == p.vendorID && words[3] == p.deviceID &&
         std::memcmp(data.data() + 16, p.pipelineCacheUUID.data(), VK_UUID_SIZE) == 0;
}

PipelineCache::PipelineCache(const vk::raii::Device& device, const vk::PhysicalDeviceProperties& properties,
                             const fs::path& dir) {
  std::vector<std::uint8_t> initial;
  if (!dir.empty()) {
    path_ = pipeline_cache_file(dir, properties);
    initial = read_file(path_);
    if (!initial.empty() && !pipeline_cache_header_matches(initial, properties)) {
      spdlog::debug("{}: not a pipeline cache of this device and driver; starting empty", path_.string());
      initial.clear();
    }
  }
  try {
    cache_ = vk::raii::PipelineCache(device, vk::PipelineCacheCreateInfo({}, initial.size(), initial.data()));
    loaded_bytes_ = initial.size();
  } catch (const vk::SystemError& e) {  // the driver refused the data: start empty
    spdlog::debug("{}: the driver refused the pipeline cache ({}); starting empty", path_.string(), e.what());
    cache_ = vk::raii::PipelineCache(device, vk::PipelineCacheCreateInfo());
  }
}

void PipelineCache::save() const {
  if (path_.empty() || !*cache_) return;
  try {
    const std::vector<std::uint8_t> data = cache_.getData();
    // Nothing new compiled, nothing kept beyond the header, or not plausibly ours.
    if (data.size() == loaded_bytes_ || data.size() <= 32 || data.size() > kMaxBytes) return;
    std::error_code ec;
    fs::create_directories(path_.parent_path(), ec);
    write_file_atomically(path_, data);
  } catch (const std::exception& e) {  // a read-only or full cache folder: keep nothing
    spdlog::debug("pipeline cache not saved: {}", e.what());
  }
}

}  // namespace splatpose::gpu
