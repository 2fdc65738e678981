#pragma once
// A compute pipeline built from embedded SPIR-V. Its interface is deliberately uniform:
// bindings 0..N-1 of set 0 (each a kind of buffer, KernelDesc::bindings), one push-constant
// block, and specialisation constants with ids 0..K-1 (workgroup size, tile size).
#include <cstdint>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "engine/vk/context.hpp"

namespace splatpose::gpu {

// What a binding of set 0 is, as the shader declares it. Texel buffers are bound through
// a buffer view of the format named. Why texels: lavapipe turns each storage-buffer load
// into a branchy loop over the SIMD lanes, a texel fetch into straight-line loads. Image
// buffers (storage texel buffers) measured no cheaper to store to than storage buffers on
// lavapipe (tests/bench/bench_engine.cpp), so the kernels still write storage buffers.
enum class BindingKind : std::uint8_t {
  storage,      // buffer Block { ... }
  uniform,      // uniform Block { ... }
  texel_vec4,   // uniform samplerBuffer, RGBA32F texels
  texel_float,  // uniform samplerBuffer, R32F texels (data not laid out in fours)
  texel_uint,   // uniform usamplerBuffer, R32UI texels
  image_vec4,   // imageBuffer, layout(rgba32f)
  image_float,  // imageBuffer, layout(r32f)
};

// n storage buffers, the common case.
inline std::vector<BindingKind> storage_buffers(std::size_t n) { return std::vector<BindingKind>(n, BindingKind::storage); }

struct KernelDesc {
  std::string name;                      // for errors and timings
  std::span<const std::uint32_t> spirv;  // from <shaders/spirv.hpp>
  std::vector<BindingKind> bindings;     // binding i of set 0
  std::uint32_t push_bytes = 0;          // size of the push-constant block (multiple of 4)
  std::vector<std::uint32_t> spec;       // specialisation constants, by id
};

// The first capability `spirv` declares that `info` does not report (subgroup vote,
// arithmetic, ballot, shuffle and the unprobed subgroup kinds; float atomic add; 64-bit
// integers and their atomics), as a phrase for an error; empty when the device has them
// all; Error if the words are not SPIR-V. A module that declares an unsupported capability
// is invalid even where the code using it never runs, so Kernel() refuses it with an Error.
std::string missing_capability(std::span<const std::uint32_t> spirv, const DeviceInfo& info);

// The descriptor bindings `spirv` declares in set 0, by binding number, as the kinds
// they can be bound as (a samplerBuffer is texel_vec4 or texel_float: SPIR-V does not
// say which); Error for a binding outside set 0 or one of a kind no BindingKind has.
std::map<std::uint32_t, std::vector<BindingKind>> declared_bindings(std::span<const std::uint32_t> spirv);

class Kernel {
 public:
  Kernel(const Context& context, KernelDesc desc);

  const std::string& name() const { return desc_.name; }
  const KernelDesc& desc() const { return desc_; }
  std::uint32_t buffer_count() const { return std::uint32_t(desc_.bindings.size()); }
  BindingKind kind(std::uint32_t binding) const { return desc_.bindings.at(binding); }
  bool is_uniform(std::uint32_t binding) const { return kind(binding) == BindingKind::uniform; }
  bool is_texel(std::uint32_t binding) const {
    const BindingKind k = kind(binding);
    return k == BindingKind::texel_vec4 || k == BindingKind::texel_float || k == BindingKind::texel_uint;
  }
  bool is_image(std::uint32_t binding) const {
    return kind(binding) == BindingKind::image_vec4 || kind(binding) == BindingKind::image_float;
  }
  // Bound through a buffer view (texel or image binding).
  bool is_view(std::uint32_t binding) const { return is_texel(binding) || is_image(binding); }
  // Texel and image bindings are bound through a buffer view of this format.
  vk::Format texel_format(std::uint32_t binding) const {
    switch (kind(binding)) {
      case BindingKind::texel_float: case BindingKind::image_float: return vk::Format::eR32Sfloat;
      case BindingKind::texel_uint: return vk::Format::eR32Uint;
      default: return vk::Format::eR32G32B32A32Sfloat;
    }
  }
  std::size_t texel_bytes(std::uint32_t binding) const { return texel_format(binding) == vk::Format::eR32G32B32A32Sfloat ? 16 : 4; }
  vk::DescriptorType descriptor_type(std::uint32_t binding) const {
    return is_texel(binding)     ? vk::DescriptorType::eUniformTexelBuffer
           : is_image(binding)   ? vk::DescriptorType::eStorageTexelBuffer
           : is_uniform(binding) ? vk::DescriptorType::eUniformBuffer
                                 : vk::DescriptorType::eStorageBuffer;
  }
  std::uint32_t push_bytes() const { return desc_.push_bytes; }
  vk::Pipeline pipeline() const { return *pipeline_; }
  vk::PipelineLayout layout() const { return *layout_; }
  vk::DescriptorSetLayout set_layout() const { return *set_layout_; }

 private:
  KernelDesc desc_;
  vk::raii::DescriptorSetLayout set_layout_{nullptr};
  vk::raii::PipelineLayout layout_{nullptr};
  vk::raii::ShaderModule module_{nullptr};
  vk::raii::Pipeline pipeline_{nullptr};
};

// Kernels built on first use and kept: one per SPIR-V module and specialisation constants.
// For a pass whose variant (spirv::<name>(key)) is chosen per call rather than once.
class KernelCache {
 public:
  explicit KernelCache(const Context& ctx) : ctx_(&ctx) {}
  // The kernel of `desc`, built the first time its module and constants are asked for;
  // Error if a later desc for them declares other bindings or another push block.
  const Kernel& get(KernelDesc desc);
  std::size_t size() const { return kernels_.size(); }

 private:
  const Context* ctx_;
  std::map<std::pair<const std::uint32_t*, std::vector<std::uint32_t>>, std::unique_ptr<Kernel>> kernels_;
};

}  // namespace splatpose::gpu
