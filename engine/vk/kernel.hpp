#pragma once
// A compute pipeline built from embedded SPIR-V. Its interface is deliberately uniform:
// bindings 0..N-1 of set 0 are storage buffers (or uniform buffers where the desc says so),
// plus one push-constant block, plus
// specialisation constants with ids 0..K-1 (workgroup size, tile size, variants).
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "engine/vk/context.hpp"

namespace splatpose::gpu {

struct KernelDesc {
  std::string name;                      // for errors and timings
  std::span<const std::uint32_t> spirv;  // from <shaders/spirv.hpp>
  std::uint32_t buffers = 0;             // buffer bindings
  std::uint32_t push_bytes = 0;          // size of the push-constant block (multiple of 4)
  std::vector<std::uint32_t> spec;       // specialisation constants, by id
  std::uint32_t uniform_bindings = 0;    // bit i set: binding i is a uniform buffer, not a storage buffer
  // Bit i set: binding i is a uniform texel buffer of vec4 (R32G32B32A32_SFLOAT; GLSL
  // `uniform samplerBuffer`, read with texelFetch). Why: lavapipe turns each storage-buffer
  // load into a branchy loop over the SIMD lanes, a texel fetch into straight-line loads.
  std::uint32_t texel_bindings = 0;
  // Bit i set: binding i is a storage texel buffer (GLSL `imageBuffer`, imageStore /
  // imageLoad). On lavapipe an image store measured no cheaper than a storage-buffer store
  // (tests/bench/bench_engine.cpp), so the kernels still write storage buffers.
  std::uint32_t image_bindings = 0;
  // Bit i set: the texel or image binding i holds float texels (R32_SFLOAT; `r32f`) instead
  // of vec4s, for data that is not laid out in groups of four.
  std::uint32_t float_texel_bindings = 0;
  // Bit i set: the texel binding i holds uint texels (R32_UINT; `usamplerBuffer`).
  std::uint32_t uint_texel_bindings = 0;
};

// The first capability `spirv` declares that `info` does not report (subgroup vote,
// arithmetic, ballot, shuffle and the unprobed subgroup kinds; float atomic add; 64-bit
// integers and their atomics), as a phrase for an error; empty when the device has them
// all; Error if the words are not SPIR-V. A module that declares an unsupported capability
// is invalid even where the code using it never runs, so Kernel() refuses it with an Error.
std::string missing_capability(std::span<const std::uint32_t> spirv, const DeviceInfo& info);

class Kernel {
 public:
  Kernel(const Context& context, KernelDesc desc);

  const std::string& name() const { return desc_.name; }
  std::uint32_t buffer_count() const { return desc_.buffers; }
  bool is_uniform(std::uint32_t binding) const { return (desc_.uniform_bindings >> binding) & 1u; }
  bool is_texel(std::uint32_t binding) const { return (desc_.texel_bindings >> binding) & 1u; }
  bool is_image(std::uint32_t binding) const { return (desc_.image_bindings >> binding) & 1u; }
  // Bound through a buffer view (texel or image binding).
  bool is_view(std::uint32_t binding) const { return is_texel(binding) || is_image(binding); }
  // Texel and image bindings are bound through a buffer view of this format.
  vk::Format texel_format(std::uint32_t binding) const {
    return (desc_.float_texel_bindings >> binding) & 1u  ? vk::Format::eR32Sfloat
           : (desc_.uint_texel_bindings >> binding) & 1u ? vk::Format::eR32Uint
                                                          : vk::Format::eR32G32B32A32Sfloat;
  }
  std::size_t texel_bytes(std::uint32_t binding) const {
    return ((desc_.float_texel_bindings | desc_.uint_texel_bindings) >> binding) & 1u ? 4 : 16;
  }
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

}  // namespace splatpose::gpu
