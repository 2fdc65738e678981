#include "engine/vk/kernel.hpp"

#include <algorithm>
#include <unordered_map>

#include "engine/core/error.hpp"

namespace splatpose::gpu {

namespace {
const char* binding_kind_name(BindingKind k) {
  switch (k) {
    case BindingKind::storage: return "a storage buffer";
    case BindingKind::uniform: return "a uniform buffer";
    case BindingKind::texel_vec4: return "a vec4 texel buffer";
    case BindingKind::texel_float: return "a float texel buffer";
    case BindingKind::texel_uint: return "a uint texel buffer";
    case BindingKind::image_vec4: return "an rgba32f image buffer";
    case BindingKind::image_float: return "an r32f image buffer";
  }
  return "?";
}
}  // namespace

std::map<std::uint32_t, std::vector<BindingKind>> declared_bindings(std::span<const std::uint32_t> spirv) {
  // spirv.hpp's values: opcodes, decorations, storage classes, image formats.
  constexpr std::uint32_t kMagic = 0x07230203;
  constexpr std::uint32_t kOpTypeInt = 21, kOpTypeImage = 25, kOpTypeSampledImage = 27, kOpTypePointer = 32,
                          kOpVariable = 59, kOpDecorate = 71;
  constexpr std::uint32_t kDecorationBlock = 2, kDecorationBufferBlock = 3, kDecorationBinding = 33,
                          kDecorationDescriptorSet = 34;
  constexpr std::uint32_t kUniformConstant = 0, kUniform = 2, kStorageBuffer = 12;
  constexpr std::uint32_t kDimBuffer = 5, kFormatUnknown = 0, kFormatRgba32f = 1, kFormatR32f = 3;
  if (spirv.size() < 5 || spirv[0] != kMagic) throw Error("malformed SPIR-V (no header)");
  struct Image {
    std::uint32_t sampled_type, dim, sampled, format;
  };
  std::unordered_map<std::uint32_t, std::uint32_t> binding_of, set_of, pointee, pointer_class, sampled_image;
  std::unordered_map<std::uint32_t, std::uint32_t> block;  // struct id -> Block or BufferBlock
  std::unordered_map<std::uint32_t, Image> images;
  std::unordered_map<std::uint32_t, bool> int_types;
  std::vector<std::pair<std::uint32_t, std::uint32_t>> variables;  // (id, pointer type)
  for (std::size_t i = 5; i < spirv.size();) {
    const std::uint32_t words = spirv[i] >> 16, opcode = spirv[i] & 0xffffu;
    if (words == 0 || i + words > spirv.size()) throw Error("malformed SPIR-V (instruction at word " + std::to_string(i) + ")");
    const std::uint32_t* w = &spirv[i];
    if (opcode == kOpDecorate && words >= 3) {
      if (w[2] == kDecorationBinding && words >= 4) binding_of[w[1]] = w[3];
      if (w[2] == kDecorationDescriptorSet && words >= 4) set_of[w[1]] = w[3];
      if (w[2] == kDecorationBlock || w[2] == kDecorationBufferBlock) block[w[1]] = w[2];
    } else if (opcode == kOpTypeInt && words >= 3) {
      int_types[w[1]] = true;
    } else if (opcode == kOpTypeImage && words >= 9) {
      images[w[1]] = {w[2], w[3], w[7], w[8]};
    } else if (opcode == kOpTypeSampledImage && words >= 3) {
      sampled_image[w[1]] = w[2];
    } else if (opcode == kOpTypePointer && words >= 4) {
      pointer_class[w[1]] = w[2];
      pointee[w[1]] = w[3];
    } else if (opcode == kOpVariable && words >= 4) {
      variables.emplace_back(w[2], w[1]);
    }
    i += words;
  }
  std::map<std::uint32_t, std::vector<BindingKind>> out;
  for (const auto& [id, pointer] : variables) {
    const auto b = binding_of.find(id);
    if (b == binding_of.end()) continue;  // not a descriptor (push constants, built-ins, locals)
    const auto s = set_of.find(id);
    if (s != set_of.end() && s->second != 0)
      throw Error("SPIR-V declares binding " + std::to_string(b->second) + " in descriptor set " +
                  std::to_string(s->second) + "; kernels use set 0 only");
    const std::uint32_t cls = pointer_class[pointer], type = pointee[pointer];
    std::vector<BindingKind> kinds;
    if (cls == kStorageBuffer || (cls == kUniform && block[type] == kDecorationBufferBlock)) {
      kinds = {BindingKind::storage};
    } else if (cls == kUniform) {
      kinds = {BindingKind::uniform};
    } else if (cls == kUniformConstant) {
      const bool sampled = sampled_image.count(type) > 0;
      const auto img = images.find(sampled ? sampled_image[type] : type);
      if (img != images.end() && img->second.dim == kDimBuffer) {
        const bool uints = int_types.count(img->second.sampled_type) > 0;
        if (sampled || img->second.sampled == 1) {
          kinds = uints ? std::vector{BindingKind::texel_uint}
                        : std::vector{BindingKind::texel_vec4, BindingKind::texel_float};
        } else if (!uints) {
          const std::uint32_t f = img->second.format;
          if (f == kFormatRgba32f || f == kFormatUnknown) kinds.push_back(BindingKind::image_vec4);
          if (f == kFormatR32f || f == kFormatUnknown) kinds.push_back(BindingKind::image_float);
        }
      }
    }
    if (kinds.empty())
      throw Error("SPIR-V declares binding " + std::to_string(b->second) + " of a kind kernels do not bind");
    out[b->second] = std::move(kinds);
  }
  return out;
}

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
  const auto declared = declared_bindings(desc_.spirv);
  for (const auto& [binding, kinds] : declared) {
    if (binding >= desc_.bindings.size())
      throw Error("kernel " + desc_.name + ": the shader declares binding " + std::to_string(binding) + ", the desc lists " +
                  std::to_string(desc_.bindings.size()));
    if (std::find(kinds.begin(), kinds.end(), desc_.bindings[binding]) == kinds.end())
      throw Error("kernel " + desc_.name + ": binding " + std::to_string(binding) + " is declared as " +
                  binding_kind_name(kinds.front()) + " in the shader, listed as " +
                  binding_kind_name(desc_.bindings[binding]));
  }
  try {
    std::vector<vk::DescriptorSetLayoutBinding> bindings;
    for (std::uint32_t i = 0; i < buffer_count(); ++i)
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

const Kernel& KernelCache::get(KernelDesc desc) {
  auto key = std::make_pair(desc.spirv.data(), desc.spec);
  auto it = kernels_.find(key);
  if (it == kernels_.end()) {
    it = kernels_.emplace(std::move(key), std::make_unique<Kernel>(*ctx_, std::move(desc))).first;
  } else if (it->second->desc().bindings != desc.bindings || it->second->push_bytes() != desc.push_bytes) {
    throw Error("kernel " + desc.name + ": asked for with other bindings or another push block than " +
                it->second->name() + ", built from the same SPIR-V");
  }
  return *it->second;
}

}  // namespace splatpose::gpu
