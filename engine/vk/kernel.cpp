#include "engine/vk/kernel.hpp"

#include "engine/core/error.hpp"

namespace splatpose::gpu {

std::string missing_capability(std::span<const std::uint32_t> spirv, const DeviceInfo& info) {
  constexpr std::uint32_t kMagic = 0x07230203, kOpCapability = 17;
  if (spirv.size() < 5 || spirv[0] != kMagic) throw Error("malformed SPIR-V (no header)");
  for (std::size_t i = 5; i < spirv.size();) {
    const std::uint32_t words = spirv[i] >> 16, opcode = spirv[i] & 0xffffu;
    if (words == 0 || i + words > spirv.size()) throw Error("malformed SPIR-V (instruction at word " + std::to_string(i) + ")");
    if (opcode == kOpCapability && words >= 2) {
      switch (spirv[i + 1]) {  // spirv.hpp's Capability values
        case 11: if (!info.int64) return "64-bit integers"; break;
        case 12: if (!info.int64_atomics_buffer) return "64-bit integer atomics"; break;
        case 62: if (!info.subgroup_vote) return "subgroup vote"; break;
        case 63: if (!info.subgroup_arithmetic) return "subgroup arithmetic"; break;
        case 64: if (!info.subgroup_ballot) return "subgroup ballot"; break;
        case 65: if (!info.subgroup_shuffle) return "subgroup shuffle"; break;
        case 66: case 67: case 68: return "a subgroup operation the probe does not check";
        case 6033:
          if (!info.float_atomic_add_buffer && !info.float_atomic_add_shared) return "float atomic add";
          break;
        default: break;  // core (Shader, GroupNonUniform basic, SampledBuffer, ...)
      }
    }
    i += words;
  }
  return "";
}

Kernel::Kernel(const Context& ctx, KernelDesc desc) : desc_(std::move(desc)) {
  if (desc_.spirv.empty()) throw Error("kernel " + desc_.name + ": empty SPIR-V");
  if (const std::string missing = missing_capability(desc_.spirv, ctx.info()); !missing.empty())
    throw Error("kernel " + desc_.name + " needs " + missing + ", which " + ctx.info().name + " does not report" +
                (ctx.info().core_features_only ? " (optional features masked: --core-features)" : ""));
  if (desc_.push_bytes % 4 != 0 || desc_.push_bytes > ctx.info().max_push_constant_bytes)
    throw Error("kernel " + desc_.name + ": push-constant block of " + std::to_string(desc_.push_bytes) +
                " bytes is not a multiple of 4 or exceeds the device limit of " +
                std::to_string(ctx.info().max_push_constant_bytes));
  if ((desc_.uniform_bindings & desc_.texel_bindings) || (desc_.uniform_bindings & desc_.image_bindings) ||
      (desc_.texel_bindings & desc_.image_bindings))
    throw Error("kernel " + desc_.name + ": a binding can be only one of uniform buffer, texel buffer, image buffer");
  if ((desc_.float_texel_bindings | desc_.uint_texel_bindings) & ~(desc_.texel_bindings | desc_.image_bindings))
    throw Error("kernel " + desc_.name + ": a float- or uint-texel binding must be a texel or an image binding");
  if (desc_.float_texel_bindings & desc_.uint_texel_bindings)
    throw Error("kernel " + desc_.name + ": a texel binding cannot hold both float and uint texels");
  try {
    std::vector<vk::DescriptorSetLayoutBinding> bindings;
    for (std::uint32_t i = 0; i < desc_.buffers; ++i)
      bindings.emplace_back(i, descriptor_type(i), 1, vk::ShaderStageFlagBits::eCompute);
    set_layout_ = vk::raii::DescriptorSetLayout(ctx.device(), vk::DescriptorSetLayoutCreateInfo({}, bindings));
    vk::PushConstantRange push(vk::ShaderStageFlagBits::eCompute, 0, desc_.push_bytes);
    vk::DescriptorSetLayout set_layout = *set_layout_;
    vk::PipelineLayoutCreateInfo layout_info({}, set_layout);
    if (desc_.push_bytes > 0) layout_info.setPushConstantRanges(push);
    layout_ = vk::raii::PipelineLayout(ctx.device(), layout_info);
    module_ = vk::raii::ShaderModule(
        ctx.device(), vk::ShaderModuleCreateInfo({}, desc_.spirv.size_bytes(), desc_.spirv.data()));
    std::vector<vk::SpecializationMapEntry> entries;
    for (std::uint32_t i = 0; i < desc_.spec.size(); ++i)
      entries.emplace_back(i, i * sizeof(std::uint32_t), sizeof(std::uint32_t));
    vk::SpecializationInfo spec(entries, vk::ArrayProxyNoTemporaries<const std::uint32_t>(desc_.spec));
    vk::PipelineShaderStageCreateInfo stage({}, vk::ShaderStageFlagBits::eCompute, *module_, "main",
                                            desc_.spec.empty() ? nullptr : &spec);
    pipeline_ = vk::raii::Pipeline(ctx.device(), ctx.pipeline_cache().get(),
                                   vk::ComputePipelineCreateInfo({}, stage, *layout_));
  } catch (const vk::SystemError& e) {
    throw Error("kernel " + desc_.name + ": pipeline creation failed (" + e.what() + ")");
  }
}

}  // namespace splatpose::gpu
