#pragma once
// The driver's compiled pipelines kept on disk between runs (VkPipelineCache): one file per
// driver build, <dir>/pipelines-<vendor>-<device>-<pipelineCacheUUID>.bin, loaded when its
// header names this device and driver, written back (atomically) when the driver's data
// changed. A missing, foreign or corrupt file only means an empty cache; a folder that
// cannot be written only means nothing is kept. Neither is an error. (lavapipe in Mesa 22.3
// keeps nothing, its data is the 32-byte header alone, and then no file is written.)
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <vector>
#include "engine/vk/vk.hpp"

namespace splatpose::gpu {

// $SPLATPOSE_CACHE_DIR, else ${XDG_CACHE_HOME:-$HOME/.cache}/splatpose; empty when neither
// can be named.
std::filesystem::path default_pipeline_cache_dir();

// dir/pipelines-<vendor>-<device>-<pipelineCacheUUID>.bin
std::filesystem::path pipeline_cache_file(const std::filesystem::path& dir, const vk::PhysicalDeviceProperties& properties);
// Whether `data` starts with a VkPipelineCacheHeaderVersionOne of this device and driver.
bool pipeline_cache_header_matches(const std::vector<std::uint8_t>& data, const vk::PhysicalDeviceProperties& properties);

class PipelineCache {
 public:
  // `dir` empty: an in-memory cache, nothing read or written.
  PipelineCache(const vk::raii::Device& device, const vk::PhysicalDeviceProperties& properties,
                const std::filesystem::path& dir);
  const vk::raii::PipelineCache& get() const { return cache_; }
  const std::filesystem::path& path() const { return path_; }  // empty when in memory only
  std::size_t loaded_bytes() const { return loaded_bytes_; }    // 0: started empty
  void save() const;

 private:
  std::filesystem::path path_;
  std::size_t loaded_bytes_ = 0;
  vk::raii::PipelineCache cache_{nullptr};
};

}  // namespace splatpose::gpu
