#include "engine/vk/commands.hpp"

#include <algorithm>
#include <array>

#include "engine/core/error.hpp"

namespace splatpose::gpu {

static constexpr std::uint32_t kSetsPerPool = 256;
// A pool's capacity: sets, and descriptors of each type (per set on average). A set that
// would overdraw any of them goes to the next pool.
static constexpr std::uint32_t kMaxBindings = 16;
static constexpr std::uint32_t kMaxUniformBindings = 2;
static constexpr std::uint32_t kMaxTexelBindings = 2;
static constexpr std::uint32_t kMaxImageBindings = 2;

Groups groups_1d(std::uint64_t count, const DeviceInfo& info) {
  const std::uint64_t max_x = std::max<std::uint32_t>(1, info.max_workgroup_count[0]);
  const std::uint64_t max_y = std::max<std::uint32_t>(1, info.max_workgroup_count[1]);
  count = std::max<std::uint64_t>(count, 1);
  if (count <= max_x) return {std::uint32_t(count), 1, 1};
  const std::uint64_t y = ceil_div(count, max_x);
  if (y > max_y) throw Error("dispatch of " + std::to_string(count) + " workgroups exceeds the device limits");
  return {std::uint32_t(ceil_div(count, y)), std::uint32_t(y), 1};
}

Commands::Commands(const Context& ctx, std::uint32_t max_stages) : ctx_(&ctx), max_stages_(max_stages) {
  buffers_ = vk::raii::CommandBuffers(
      ctx.device(), vk::CommandBufferAllocateInfo(*ctx.command_pool(), vk::CommandBufferLevel::ePrimary, 1));
  fence_ = vk::raii::Fence(ctx.device(), vk::FenceCreateInfo());
  if (ctx.info().timestamps)
    queries_ = vk::raii::QueryPool(ctx.device(),
                                   vk::QueryPoolCreateInfo({}, vk::QueryType::eTimestamp, max_stages_ + 1));
}

void Commands::begin_if_needed() {
  if (recording_) return;
  const vk::raii::CommandBuffer& cmd = buffers_[0];
  cmd.begin(vk::CommandBufferBeginInfo(vk::CommandBufferUsageFlagBits::eOneTimeSubmit));
  if (*queries_) cmd.resetQueryPool(*queries_, 0, max_stages_ + 1);
  recording_ = true;
}

vk::DescriptorSet Commands::allocate_set(const Kernel& kernel) {
  PoolUse need{1, 0, 0, 0, 0};
  for (std::uint32_t b = 0; b < kernel.buffer_count(); ++b)
    ++(kernel.is_texel(b)     ? need.texel
       : kernel.is_image(b)   ? need.image
       : kernel.is_uniform(b) ? need.uniform
                              : need.storage);
  PoolUse& use = last_pool_use_;
  const bool fits = use.sets + need.sets <= kSetsPerPool && use.storage + need.storage <= kSetsPerPool * kMaxBindings &&
                    use.uniform + need.uniform <= kSetsPerPool * kMaxUniformBindings &&
                    use.texel + need.texel <= kSetsPerPool * kMaxTexelBindings &&
                    use.image + need.image <= kSetsPerPool * kMaxImageBindings;
  if (pools_used_ == 0 || !fits) {  // the next pool: a reset one, else a new one
    if (pools_used_ == pools_.size()) {
      const std::array<vk::DescriptorPoolSize, 4> sizes{
          vk::DescriptorPoolSize(vk::DescriptorType::eStorageBuffer, kSetsPerPool * kMaxBindings),
          vk::DescriptorPoolSize(vk::DescriptorType::eUniformBuffer, kSetsPerPool * kMaxUniformBindings),
          vk::DescriptorPoolSize(vk::DescriptorType::eUniformTexelBuffer, kSetsPerPool * kMaxTexelBindings),
          vk::DescriptorPoolSize(vk::DescriptorType::eStorageTexelBuffer, kSetsPerPool * kMaxImageBindings)};
      pools_.emplace_back(ctx_->device(), vk::DescriptorPoolCreateInfo({}, kSetsPerPool, sizes));
    }
    ++pools_used_;
    use = {};
  }
  use.sets += need.sets;
  use.storage += need.storage;
  use.uniform += need.uniform;
  use.texel += need.texel;
  use.image += need.image;
  vk::DescriptorSetLayout layout = kernel.set_layout();
  vk::DescriptorSetAllocateInfo info(*pools_[pools_used_ - 1], layout);
  vk::DescriptorSet set;
  vk::Result r = static_cast<vk::Result>(ctx_->device().getDispatcher()->vkAllocateDescriptorSets(
      *ctx_->device(), reinterpret_cast<const VkDescriptorSetAllocateInfo*>(&info),
      reinterpret_cast<VkDescriptorSet*>(&set)));
  if (r != vk::Result::eSuccess) throw Error("kernel " + kernel.name() + ": descriptor set allocation failed");
  return set;  // freed with its pool
}

void Commands::barrier() {
  const auto access = vk::AccessFlagBits::eShaderRead | vk::AccessFlagBits::eShaderWrite |
                      vk::AccessFlagBits::eUniformRead | vk::AccessFlagBits::eTransferRead |
                      vk::AccessFlagBits::eTransferWrite;
  const auto stages = vk::PipelineStageFlagBits::eComputeShader | vk::PipelineStageFlagBits::eTransfer;
  vk::MemoryBarrier b(access, access);
  buffers_[0].pipelineBarrier(stages, stages, {}, b, {}, {});
}

void Commands::dispatch(const Kernel& kernel, std::initializer_list<Binding> buffers, const void* push,
                        std::size_t push_bytes, Groups groups) {
  if (buffers.size() != kernel.buffer_count())
    throw Error("kernel " + kernel.name() + ": bound " + std::to_string(buffers.size()) + " buffers, it takes " +
                std::to_string(kernel.buffer_count()));
  if (push_bytes != kernel.push_bytes())
    throw Error("kernel " + kernel.name() + ": push constants of " + std::to_string(push_bytes) + " bytes, it takes " +
                std::to_string(kernel.push_bytes()));
  const DeviceInfo& info = ctx_->info();
  if (groups.x > info.max_workgroup_count[0] || groups.y > info.max_workgroup_count[1] ||
      groups.z > info.max_workgroup_count[2])
    throw Error("kernel " + kernel.name() + ": dispatch exceeds the device's workgroup-count limit");
  if (groups.x == 0 || groups.y == 0 || groups.z == 0) return;
  begin_if_needed();

  vk::DescriptorSet set = allocate_set(kernel);
  std::vector<vk::DescriptorBufferInfo> infos;
  std::vector<vk::BufferView> views(buffers.size());  // by binding, for the texel ones
  infos.reserve(buffers.size());
  std::uint32_t binding = 0;
  for (const Binding& b : buffers) {
    const std::size_t size = b.buffer->size();
    const std::size_t range = b.range ? b.range : size - std::min(b.offset, size);
    if (b.offset + range > size)
      throw Error("kernel " + kernel.name() + ": binding " + std::to_string(binding) + " overruns " + b.buffer->label());
    if (kernel.is_uniform(binding) &&
        (range > info.max_uniform_buffer_range || b.offset % std::max<std::uint64_t>(info.min_uniform_buffer_offset_alignment, 1)))
      throw Error("kernel " + kernel.name() + ": uniform binding " + std::to_string(binding) + " of " + b.buffer->label() +
                  " exceeds the device's uniform-buffer range or offset alignment");
    infos.emplace_back(b.buffer->handle(), b.offset, b.range ? b.range : VK_WHOLE_SIZE);
    if (kernel.is_view(binding)) {
      // Whole texels only: a trailing partial texel (a range not a multiple of the texel
      // size) is not addressable, as it would not be through a vec4 storage-buffer array.
      const std::size_t texel = kernel.texel_bytes(binding);
      const std::size_t texels = range / texel;
      if (texels == 0 || texels > info.max_texel_buffer_elements ||
          b.offset % std::max<std::uint64_t>(info.min_texel_buffer_offset_alignment, 1))
        throw Error("kernel " + kernel.name() + ": texel binding " + std::to_string(binding) + " of " +
                    b.buffer->label() + " (" + std::to_string(range) +
                    " bytes) is empty or exceeds the device's texel-buffer size or offset alignment");
      views[binding] = *views_.emplace_back(ctx_->device(), vk::BufferViewCreateInfo({}, b.buffer->handle(),
                                                                                  kernel.texel_format(binding),
                                                                                  b.offset, texels * texel));
    }
    ++binding;
  }
  std::vector<vk::WriteDescriptorSet> writes;
  for (std::uint32_t i = 0; i < infos.size(); ++i) {
    if (kernel.is_view(i)) writes.emplace_back(set, i, 0, 1, kernel.descriptor_type(i), nullptr, nullptr, &views[i]);
    else writes.emplace_back(set, i, 0, 1, kernel.descriptor_type(i), nullptr, &infos[i]);
  }
  ctx_->device().updateDescriptorSets(writes, {});

  const vk::raii::CommandBuffer& cmd = buffers_[0];
  cmd.bindPipeline(vk::PipelineBindPoint::eCompute, kernel.pipeline());
  cmd.bindDescriptorSets(vk::PipelineBindPoint::eCompute, kernel.layout(), 0, set, {});
  if (push_bytes > 0)
    cmd.pushConstants<std::uint8_t>(kernel.layout(), vk::ShaderStageFlagBits::eCompute, 0,
                                    vk::ArrayProxy<const std::uint8_t>(std::uint32_t(push_bytes),
                                                                       static_cast<const std::uint8_t*>(push)));
  cmd.dispatch(groups.x, groups.y, groups.z);
  barrier();
}

void Commands::fill(const Buffer& buffer, std::uint32_t value) {
  begin_if_needed();
  buffers_[0].fillBuffer(buffer.handle(), 0, VK_WHOLE_SIZE, value);
  barrier();
}

void Commands::copy(const Buffer& src, const Buffer& dst, std::size_t bytes, std::size_t src_offset,
                    std::size_t dst_offset) {
  if (src_offset + bytes > src.size() || dst_offset + bytes > dst.size())
    throw Error("copy " + src.label() + " -> " + dst.label() + ": range out of bounds");
  if (bytes == 0) return;
  begin_if_needed();
  buffers_[0].copyBuffer(src.handle(), dst.handle(), vk::BufferCopy(src_offset, dst_offset, bytes));
  barrier();
}

void Commands::stage(const std::string& name) {
  if (!*queries_) return;
  if (stage_names_.size() >= max_stages_) throw Error("too many timing stages in one submission");
  begin_if_needed();
  buffers_[0].writeTimestamp(vk::PipelineStageFlagBits::eBottomOfPipe, *queries_, std::uint32_t(stage_names_.size()));
  stage_names_.push_back(name);
}

void Commands::submit_and_wait() {
  begin_if_needed();
  const vk::raii::CommandBuffer& cmd = buffers_[0];
  const std::uint32_t marks = std::uint32_t(stage_names_.size());
  if (*queries_ && marks > 0) cmd.writeTimestamp(vk::PipelineStageFlagBits::eBottomOfPipe, *queries_, marks);
  vk::MemoryBarrier to_host(vk::AccessFlagBits::eShaderWrite | vk::AccessFlagBits::eTransferWrite,
                            vk::AccessFlagBits::eHostRead);
  cmd.pipelineBarrier(vk::PipelineStageFlagBits::eComputeShader | vk::PipelineStageFlagBits::eTransfer,
                      vk::PipelineStageFlagBits::eHost, {}, to_host, {}, {});
  cmd.end();
  recording_ = false;
  vk::CommandBuffer raw = *cmd;
  try {
    ctx_->queue().submit(vk::SubmitInfo({}, {}, raw), *fence_);
    if (ctx_->device().waitForFences(*fence_, VK_TRUE, UINT64_MAX) != vk::Result::eSuccess)
      throw Error("Vulkan: waiting for the device failed");
  } catch (const vk::DeviceLostError&) {
    throw Error(ctx_->info().name + ": the Vulkan device was lost while running a submission");
  }
  ctx_->device().resetFences(*fence_);

  times_.clear();
  if (*queries_ && marks > 0) {
    std::vector<std::uint64_t> ticks(marks + 1);
    vk::Result r = static_cast<vk::Result>(ctx_->device().getDispatcher()->vkGetQueryPoolResults(
        *ctx_->device(), *queries_, 0, marks + 1, ticks.size() * sizeof(std::uint64_t), ticks.data(),
        sizeof(std::uint64_t), VK_QUERY_RESULT_64_BIT | VK_QUERY_RESULT_WAIT_BIT));
    if (r == vk::Result::eSuccess) {
      for (std::uint32_t i = 0; i < marks; ++i) {
        double ms = double(ticks[i + 1] - ticks[i]) * ctx_->info().timestamp_period_ns * 1e-6;
        auto it = std::find_if(times_.begin(), times_.end(), [&](const StageTime& t) { return t.name == stage_names_[i]; });
        if (it == times_.end()) times_.push_back({stage_names_[i], ms});
        else it->ms += ms;
      }
    }
  }
  // The submission is complete: its descriptor sets may go, and the object records anew.
  // The pools are reset, not destroyed: recreating them each submission (large host
  // allocations in the driver) slowed the CPU work after it (`bench`: SIFT +20 ms).
  for (std::size_t i = 0; i < pools_used_; ++i) pools_[i].reset();
  views_.clear();
  pools_used_ = 0;
  last_pool_use_ = {};
  stage_names_.clear();
}

}  // namespace splatpose::gpu
