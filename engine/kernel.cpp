#include "engine/kernel.hpp"

#include "core/error.hpp"

namespace splatpose::gpu {

Kernel::Kernel(const Context& ctx, KernelDesc desc) : desc_(std::move(desc)) {
  if (desc_.spirv.empty()) throw Error("kernel " + desc_.name + ": empty SPIR-V");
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
    pipeline_ = vk::raii::Pipeline(ctx.device(), nullptr, vk::ComputePipelineCreateInfo({}, stage, *layout_));
  } catch (const vk::SystemError& e) {
    throw Error("kernel " + desc_.name + ": pipeline creation failed (" + e.what() + ")");
  }
}

}  // namespace splatpose::gpu
