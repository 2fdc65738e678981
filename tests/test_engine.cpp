// The Vulkan engine: probe, buffers (mapped and staged), kernels with push and
// specialisation constants, large split dispatches, timestamps, errors, validation capture.
#include <shaders/spirv.hpp>
#include <tests/shaders/spirv.hpp>

#include <cstring>
#include <nlohmann/json.hpp>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/vk/commands.hpp"
#include "engine/vk/device_info.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;
using namespace splatpose::gpu;
namespace fs = std::filesystem;

namespace {

class Engine : public testkit::DeviceTest {};

struct AxpyPush {
  float a;
  std::uint32_t n;
};

TEST_F(Engine, ProbeReportsSaneCapabilities) {
  const DeviceInfo& d = ctx().info();
  EXPECT_FALSE(d.name.empty());
  ASSERT_GT(d.subgroup_size, 0u);
  EXPECT_EQ(d.subgroup_size & (d.subgroup_size - 1), 0u) << "subgroup size is a power of two";
  EXPECT_GE(d.max_storage_buffer_range, 1u << 27);
  EXPECT_GE(d.max_shared_memory_bytes, 16384u);
  EXPECT_FALSE(d.memory_types.empty());
  if (d.driver_name == "llvmpipe") {
    EXPECT_EQ(d.subgroup_size, 8u);
    EXPECT_EQ(d.type, DeviceType::cpu);
    EXPECT_TRUE(d.float_atomic_add_buffer);
    EXPECT_TRUE(d.unified_memory);
  }
  auto j = to_json(d);
  EXPECT_EQ(j["subgroup_size"], d.subgroup_size);
  EXPECT_EQ(j["float_atomics"]["buffer_add_f32"], d.float_atomic_add_buffer);
}

// A kernel that declares a capability the device lacks is refused before Vulkan sees it.
// What a device without subgroup operations, float atomics or int64 runs (the staged forward
// compositor, the backward compositors without the subgroup reduction, the projection,
// the sort) declares none of them.
TEST(EngineCapabilities, KernelsDeclareOnlyWhatTheDeviceReports) {
  const DeviceInfo bare;  // nothing optional reported
  for (bool texels : {false, true})
    for (std::span<const std::uint32_t> k :
         {spirv::render_composite_backward({.texel_reads = texels}), spirv::render_project({.texel_reads = texels}),
          spirv::render_project_backward({.texel_reads = texels}),
          spirv::primitives_radix_histogram({.texel_reads = texels}),
          spirv::primitives_radix_scatter({.texel_reads = texels}), spirv::train_adam({.texel_reads = texels})})
      EXPECT_EQ(missing_capability(k, bare), "") << "texel reads " << texels;
  for (std::span<const std::uint32_t> k : {spirv::render_composite, spirv::render_depth_range, spirv::render_emit_keys})
    EXPECT_EQ(missing_capability(k, bare), "");
  EXPECT_EQ(missing_capability(spirv::render_composite_backward({.reduce = true}), bare), "subgroup vote");
  EXPECT_EQ(missing_capability(spirv::render_composite_direct, bare), "subgroup arithmetic");
  EXPECT_EQ(missing_capability(spirv::render_composite_backward({.float_atomics = true}), bare), "float atomic add");
  DeviceInfo subgroups = bare;
  subgroups.subgroup_vote = subgroups.subgroup_arithmetic = true;
  EXPECT_EQ(missing_capability(spirv::render_composite_backward({.reduce = true, .texel_reads = true}), subgroups), "");
  EXPECT_EQ(missing_capability(spirv::render_composite_backward({.float_atomics = true, .reduce = true}), subgroups),
            "float atomic add");
  const std::uint32_t not_spirv[6] = {1, 2, 3, 4, 5, 6};
  EXPECT_THROW(missing_capability(not_spirv, bare), Error);
}

TEST_F(Engine, SelectsDevicesByIndexOrNameAndRejectsUnknownOnes) {
  auto devices = enumerate_devices();
  ASSERT_FALSE(devices.empty());
  EXPECT_EQ(select_device(devices, "0").index, 0u);
  EXPECT_EQ(select_device(devices, devices[0].name.substr(0, 4)).index, devices[0].index);
  EXPECT_THROW(select_device(devices, "99"), Error);
  EXPECT_THROW(select_device(devices, "no-such-gpu-name"), Error);
  // Ranking: a discrete device beats a CPU one.
  std::vector<DeviceInfo> fake(2);
  fake[0].index = 0;
  fake[0].type = DeviceType::cpu;
  fake[1].index = 1;
  fake[1].type = DeviceType::discrete;
  EXPECT_EQ(select_device(fake, "").index, 1u);
}

TEST_F(Engine, BufferRoundTripMappedAndStaged) {
  for (bool staged : {false, true}) {
    Buffer b(ctx(), 4096, "round trip", BufferOptions{staged});
    EXPECT_EQ(b.host_mapped(), !staged && ctx().info().unified_memory);
    std::vector<std::uint32_t> data(1024);
    for (std::uint32_t i = 0; i < 1024; ++i) data[i] = i * 2654435761u;
    b.upload(data);
    EXPECT_EQ(b.download<std::uint32_t>(1024), data);
    std::vector<std::uint32_t> part = {7, 8, 9};
    b.upload(part, 400);
    EXPECT_EQ(b.download<std::uint32_t>(3, 400), part);
    EXPECT_EQ(b.download<std::uint32_t>(1, 396)[0], data[99]);
    EXPECT_THROW(b.upload(data, 4), Error);
    EXPECT_THROW(b.download<std::uint32_t>(2, 4092), Error);
  }
}

TEST_F(Engine, OversizedBufferIsAnErrorNamingIt) {
  try {
    Buffer b(ctx(), ctx().info().max_storage_buffer_range + 4, "huge thing");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("huge thing"), std::string::npos) << e.what();
  }
}

TEST_F(Engine, KernelPushAndSpecialisationConstants) {
  const float bias = 0.25f;
  std::uint32_t bias_bits;
  std::memcpy(&bias_bits, &bias, 4);
  Kernel axpy(ctx(), {.name = "axpy",
                      .spirv = spirv::testing_axpy,
                      .bindings = storage_buffers(2),
                      .push_bytes = sizeof(AxpyPush),
                      .spec = {64, bias_bits}});
  // More workgroups than one dimension allows on lavapipe (65535), so groups_1d splits.
  const std::uint32_t n = 65536 * 64 + 77;
  std::vector<float> x(n), y(n);
  for (std::uint32_t i = 0; i < n; ++i) {
    x[i] = float(i % 1000) * 0.5f;
    y[i] = float(i % 7);
  }
  for (bool staged : {false, true}) {
    Buffer bx(ctx(), n * 4, "x", {staged}), by(ctx(), n * 4, "y", {staged});
    bx.upload(x);
    by.upload(y);
    Commands cmd(ctx());
    const Groups g = groups_1d(ceil_div(n, 64), ctx().info());
    EXPECT_GT(g.y, 1u);
    cmd.dispatch(axpy, {&bx, &by}, AxpyPush{2.0f, n}, g);
    cmd.dispatch(axpy, {&bx, &by}, AxpyPush{-1.0f, n}, g);  // depends on the first: barrier
    cmd.submit_and_wait();
    auto out = by.download<float>(n);
    std::size_t bad = 0;
    for (std::uint32_t i = 0; i < n; ++i) bad += out[i] != x[i] + y[i] + 2 * bias;
    EXPECT_EQ(bad, 0u);
  }
}

TEST_F(Engine, DispatchChecksItsArguments) {
  Kernel axpy(ctx(), {.name = "axpy",
                      .spirv = spirv::testing_axpy,
                      .bindings = storage_buffers(2),
                      .push_bytes = sizeof(AxpyPush),
                      .spec = {64, 0}});
  Buffer b(ctx(), 64, "b");
  Commands cmd(ctx());
  EXPECT_THROW(cmd.dispatch(axpy, {&b}, AxpyPush{1, 1}, {1, 1, 1}), Error);
  EXPECT_THROW(cmd.dispatch(axpy, {&b, &b}, std::uint32_t(1), {1, 1, 1}), Error);
  EXPECT_THROW(cmd.dispatch(axpy, {&b, &b}, AxpyPush{1, 1}, {ctx().info().max_workgroup_count[0] + 1, 1, 1}), Error);
  EXPECT_THROW(Kernel(ctx(), {.name = "empty", .bindings = storage_buffers(1)}), Error);
  EXPECT_THROW(Kernel(ctx(), {.name = "odd push", .spirv = spirv::testing_axpy, .bindings = storage_buffers(2), .push_bytes = 6}),
               Error);
}

// x[i] = i / 2: exact in float, distinct per element.
std::vector<float> half_ramp(std::size_t n) {
  std::vector<float> x(n);
  for (size_t i = 0; i < n; ++i) x[i] = float(i) * 0.5f;
  return x;
}

Buffer upload(const Context& c, const std::vector<float>& x, const std::string& label) {
  Buffer b(c, x.size() * 4, label);
  b.upload(x);
  return b;
}

// The window kernels: binding 0 read as `in`, binding 1 written, a uint count pushed.
Kernel window_kernel(const Context& c, const char* name, std::span<const std::uint32_t> spirv, BindingKind in) {
  return Kernel(c, {.name = name, .spirv = spirv, .bindings = {in, BindingKind::storage}, .push_bytes = 4});
}

TEST_F(Engine, UniformBufferWindowBindingAndItsChecks) {
  // Binding 0 of uniform_window.comp is a uniform buffer: bound to a window of a larger
  // buffer, the kernel sees the window's floats from its start.
  Kernel k = window_kernel(ctx(), "uniform_window", spirv::testing_uniform_window, BindingKind::uniform);
  EXPECT_TRUE(k.is_uniform(0));
  EXPECT_FALSE(k.is_uniform(1));
  const std::vector<float> x = half_ramp(1024);
  Buffer bx = upload(ctx(), x, "x"), by(ctx(), 256 * 4, "y");
  Commands cmd(ctx());
  const std::size_t offset = 512;  // bytes: a multiple of every device's uniform offset alignment (<= 256)
  cmd.dispatch(k, {Binding(bx, offset, 256 * 4), &by}, std::uint32_t(256), {4, 1, 1});
  cmd.submit_and_wait();
  const auto y = by.download<float>(256);
  std::size_t bad = 0;
  for (size_t i = 0; i < 256; ++i) bad += y[i] != 2.0f * x[offset / 4 + i];
  EXPECT_EQ(bad, 0u);
  // A window past the end, beyond the device's uniform range, or misaligned: Error, not a
  // validation message or a crash.
  EXPECT_THROW(cmd.dispatch(k, {Binding(bx, 4096 - 512, 1024), &by}, std::uint32_t(1), {1, 1, 1}), Error);
  const std::size_t too_big = std::size_t(ctx().info().max_uniform_buffer_range) + 256;
  Buffer big(ctx(), too_big, "big");
  EXPECT_THROW(cmd.dispatch(k, {&big, &by}, std::uint32_t(1), {1, 1, 1}), Error);
  if (ctx().info().min_uniform_buffer_offset_alignment > 4) {
    EXPECT_THROW(cmd.dispatch(k, {Binding(bx, 4, 1024), &by}, std::uint32_t(1), {1, 1, 1}), Error);
  }
  EXPECT_GE(ctx().info().max_uniform_buffer_range, 16384u);  // the Vulkan minimum
}

TEST_F(Engine, TexelBufferWindowBindingAndItsChecks) {
  // Binding 0 of texel_window.comp is a uniform texel buffer of vec4: bound to a window of a
  // larger buffer, texel i is float 4 i of the window; the view holds whole texels only.
  Kernel k = window_kernel(ctx(), "texel_window", spirv::testing_texel_window, BindingKind::texel_vec4);
  EXPECT_TRUE(k.is_texel(0));
  EXPECT_FALSE(k.is_texel(1));
  EXPECT_EQ(k.descriptor_type(0), vk::DescriptorType::eUniformTexelBuffer);
  const std::vector<float> x = half_ramp(1024);
  Buffer bx = upload(ctx(), x, "x"), by(ctx(), 65 * 16, "y");
  Commands cmd(ctx());
  const std::size_t offset = 1024;  // bytes: a multiple of every device's texel offset alignment (<= 256)
  // 64 texels and 2 floats: the partial texel is not part of the view.
  cmd.dispatch(k, {Binding(bx, offset, 64 * 16 + 8), &by}, std::uint32_t(64), {1, 1, 1});
  cmd.submit_and_wait();
  const auto y = by.download<float>(65 * 4);
  std::size_t bad = 0;
  for (size_t i = 0; i < 256; ++i) bad += y[i] != 2.0f * x[offset / 4 + i];
  EXPECT_EQ(bad, 0u);
  EXPECT_EQ(y[256], 64.0f);  // textureSize: the whole texels of the window
  // Past the end, empty, or misaligned: Error, not a validation message or a crash.
  EXPECT_THROW(cmd.dispatch(k, {Binding(bx, 4096 - 512, 1024), &by}, std::uint32_t(1), {1, 1, 1}), Error);
  EXPECT_THROW(cmd.dispatch(k, {Binding(bx, 0, 8), &by}, std::uint32_t(1), {1, 1, 1}), Error);
  if (ctx().info().min_texel_buffer_offset_alignment > 4) {
    EXPECT_THROW(cmd.dispatch(k, {Binding(bx, 4, 1024), &by}, std::uint32_t(1), {1, 1, 1}), Error);
  }
  EXPECT_GE(ctx().info().max_texel_buffer_elements, 65536u);  // the Vulkan minimum
  // The limit every texel-read variant checks before it is taken.
  EXPECT_TRUE(ctx().info().fits_texel_view(ctx().info().max_texel_buffer_elements));
  EXPECT_FALSE(ctx().info().fits_texel_view(std::uint64_t(ctx().info().max_texel_buffer_elements) + 1));
  // Listed as what the shader does not declare: Error naming the binding.
  try {
    Kernel(ctx(), {.name = "as uniform",
                   .spirv = spirv::testing_texel_window,
                   .bindings = {BindingKind::uniform, BindingKind::storage},
                   .push_bytes = 4});
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("binding 0 is declared as a vec4 texel buffer"), std::string::npos) << e.what();
  }
  // Fewer bindings than the shader declares: Error.
  EXPECT_THROW(Kernel(ctx(), {.name = "short", .spirv = spirv::testing_texel_window, .bindings = {BindingKind::texel_vec4}, .push_bytes = 4}),
               Error);
}

// The cache builds a kernel once per module and specialisation constants, and refuses a
// second description of them that binds differently.
TEST_F(Engine, KernelCacheBuildsOncePerModuleAndConstants) {
  KernelCache cache(ctx());
  auto desc = [](std::uint32_t bias_bits, std::size_t bindings) {
    return KernelDesc{.name = "axpy",
                      .spirv = spirv::testing_axpy,
                      .bindings = storage_buffers(bindings),
                      .push_bytes = sizeof(AxpyPush),
                      .spec = {64, bias_bits}};
  };
  const Kernel& a = cache.get(desc(0, 2));
  EXPECT_EQ(&cache.get(desc(0, 2)), &a);
  EXPECT_NE(&cache.get(desc(1, 2)), &a);
  EXPECT_EQ(cache.size(), 2u);
  EXPECT_THROW(cache.get(desc(0, 3)), Error);
}

TEST_F(Engine, FloatTexelAndImageBindingsReadAndWriteLikeStorageBuffers) {
  // One computation, y[i] = x[i] + ... + x[min(i + 3, n - 1)], through every access path the
  // engine binds (shaders/testing/access_*.comp, the kernels of bench_engine): float and
  // vec4 texel reads, float and vec4 image writes, vec4 image reads, against C++.
  const std::uint32_t n = 4 * 301;  // not a multiple of the workgroup
  const std::vector<float> x = half_ramp(n);
  Buffer bx = upload(ctx(), x, "x"), by(ctx(), n * 4, "y");
  struct Path {
    KernelDesc desc;
    bool vec4;
  };
  using enum BindingKind;
  auto path = [](const char* name, std::span<const std::uint32_t> spirv, BindingKind in, BindingKind out, bool vec4) {
    return Path{{.name = name, .spirv = spirv, .bindings = {in, out}, .push_bytes = 4}, vec4};
  };
  const std::vector<Path> paths = {
      path("access_ssbo", spirv::testing_access_ssbo, storage, storage, false),
      path("access_texel", spirv::testing_access_texel, texel_float, storage, false),
      path("access_image", spirv::testing_access_image, texel_float, image_float, false),
      path("access4_ssbo", spirv::testing_access4_ssbo, storage, storage, true),
      path("access4_texel", spirv::testing_access4_texel, texel_vec4, storage, true),
      path("access4_image", spirv::testing_access4_image, texel_vec4, image_vec4, true),
      path("access4_imageload", spirv::testing_access4_imageload, image_vec4, image_vec4, true)};
  for (const Path& p : paths) {
    Kernel k(ctx(), p.desc);
    const std::uint32_t items = p.vec4 ? n / 4 : n, width = p.vec4 ? 4 : 1;
    Commands cmd(ctx());
    cmd.fill(by, 0);
    cmd.dispatch(k, {&bx, &by}, items, {(items + 63) / 64, 1, 1});
    cmd.submit_and_wait();
    const auto y = by.download<float>(n);
    std::size_t bad = 0;
    for (std::uint32_t i = 0; i < items; ++i)
      for (std::uint32_t c = 0; c < width; ++c) {
        float want = 0;
        for (std::uint32_t t = 0; t < 4; ++t) want += x[std::min(i + t, items - 1) * width + c];
        bad += std::abs(y[i * width + c] - want) > 1e-5f * std::abs(want) + 1e-6f;
      }
    EXPECT_EQ(bad, 0u) << p.desc.name;
  }
  Kernel image(ctx(), paths[2].desc);
  EXPECT_TRUE(image.is_image(1));
  EXPECT_EQ(image.descriptor_type(1), vk::DescriptorType::eStorageTexelBuffer);
  EXPECT_EQ(image.texel_format(0), vk::Format::eR32Sfloat);
  EXPECT_EQ(image.texel_bytes(0), 4u);
  // A texel binding listed for a storage buffer, a texel for an image, an r32f image for
  // an rgba32f one, or float texels for uint ones: Error, before Vulkan sees the mismatch.
  auto mismatch = [&](std::span<const std::uint32_t> spirv, std::vector<BindingKind> bindings) {
    return Kernel(ctx(), {.name = "bad", .spirv = spirv, .bindings = std::move(bindings), .push_bytes = 4});
  };
  EXPECT_THROW(mismatch(spirv::testing_access_ssbo, {texel_float, storage}), Error);
  EXPECT_THROW(mismatch(spirv::testing_access_image, {texel_float, texel_float}), Error);
  EXPECT_THROW(mismatch(spirv::testing_access4_image, {texel_vec4, image_float}), Error);
  // uint texels (the sort's keys, the compositors' sorted ids): R32_UINT, 4 bytes.
  const std::span<const std::uint32_t> histogram = spirv::primitives_radix_histogram({.texel_reads = true});
  EXPECT_THROW(Kernel(ctx(), {.name = "bad", .spirv = histogram, .bindings = {texel_float, storage, storage}, .push_bytes = 32}),
               Error);
  Kernel uints(ctx(), {.name = "uints", .spirv = histogram, .bindings = {texel_uint, storage, storage}, .push_bytes = 32});
  EXPECT_EQ(uints.texel_format(0), vk::Format::eR32Uint);
  EXPECT_EQ(uints.texel_bytes(0), 4u);
}

TEST_F(Engine, ManyTexelSetsInOneSubmissionSpillToTheNextPool) {
  // 200 dispatches of 4 texel bindings in one recording: 800 texel descriptors in 200 sets,
  // more than a pool's 512, though fewer sets than its 256. Commands must move to the next
  // pool by descriptor count, not only by set count (lavapipe does not enforce the counts,
  // so the pool count is what shows it); every dispatch must have run.
  using enum BindingKind;
  Kernel k(ctx(), {.name = "texel_sum",
                   .spirv = spirv::testing_texel_sum,
                   .bindings = {texel_vec4, texel_vec4, texel_vec4, texel_vec4, storage},
                   .push_bytes = 8});
  const std::vector<float> x = half_ramp(256);  // 64 texels
  Buffer bx = upload(ctx(), x, "x");
  const std::uint32_t dispatches = 200, texels = 64;
  Buffer by(ctx(), std::size_t(dispatches) * texels * 16, "y");
  Commands cmd(ctx());
  struct Push {
    std::uint32_t n, base;
  };
  for (std::uint32_t d = 0; d < dispatches; ++d) cmd.dispatch(k, {&bx, &bx, &bx, &bx, &by}, Push{texels, d * texels}, {1, 1, 1});
  EXPECT_EQ(cmd.pools_in_use(), 2u);  // 128 sets (512 texels) in the first, 72 in the second
  cmd.submit_and_wait();
  EXPECT_EQ(cmd.pools_in_use(), 0u);
  const auto y = by.download<float>(std::size_t(dispatches) * texels * 4);
  std::size_t bad = 0;
  for (size_t i = 0; i < y.size(); ++i) bad += y[i] != 4.0f * x[i % x.size()];
  EXPECT_EQ(bad, 0u);
}

TEST_F(Engine, TimesEachNamedStage) {
  if (!ctx().info().timestamps) GTEST_SKIP() << "device has no timestamps";
  Kernel axpy(ctx(), {.name = "axpy",
                      .spirv = spirv::testing_axpy,
                      .bindings = storage_buffers(2),
                      .push_bytes = sizeof(AxpyPush),
                      .spec = {64, 0}});
  const std::uint32_t n = 1 << 20;
  Buffer bx(ctx(), n * 4, "x"), by(ctx(), n * 4, "y");
  Commands cmd(ctx());
  cmd.stage("fill");
  cmd.fill(bx, 0);
  cmd.fill(by, 0);
  cmd.stage("axpy");
  for (int i = 0; i < 3; ++i) cmd.dispatch(axpy, {&bx, &by}, AxpyPush{1, n}, groups_1d(n / 64, ctx().info()));
  cmd.stage("fill");
  cmd.fill(bx, 1);
  cmd.submit_and_wait();
  auto times = cmd.stage_times();
  ASSERT_EQ(times.size(), 2u);
  EXPECT_EQ(times[0].name, "fill");
  EXPECT_EQ(times[1].name, "axpy");
  EXPECT_GT(times[1].ms, 0.0);
  EXPECT_GE(times[0].ms, 0.0);
  // The object records anew after a submission.
  cmd.stage("again");
  cmd.fill(bx, 2);
  cmd.submit_and_wait();
  ASSERT_EQ(cmd.stage_times().size(), 1u);
  EXPECT_EQ(bx.download<std::uint32_t>(1)[0], 2u);
}

TEST_F(Engine, ValidationMessagesAreCaptured) {
  ASSERT_TRUE(ctx().validation_enabled());
  // maxSets = 0 is invalid usage (VUID-VkDescriptorPoolCreateInfo-maxSets-00301).
  VkDescriptorPoolSize size{VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, 1};
  VkDescriptorPoolCreateInfo info{VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO, nullptr, 0, 0, 1, &size};
  VkDescriptorPool pool = VK_NULL_HANDLE;
  const auto& d = ctx().device();
  d.getDispatcher()->vkCreateDescriptorPool(*d, &info, nullptr, &pool);
  if (pool) d.getDispatcher()->vkDestroyDescriptorPool(*d, pool, nullptr);
  auto messages = ctx().take_validation_messages();
  ASSERT_FALSE(messages.empty()) << "the validation layer's messages do not reach the test";
  EXPECT_NE(messages[0].find("maxSets"), std::string::npos) << messages[0];
}

}  // namespace

namespace {

// A foreign, truncated or corrupt pipeline cache file is an empty cache: the context opens,
// kernels build and run (validation on), and the header check tells the files apart.
TEST(EnginePipelineCache, ForeignOrCorruptFilesAreAnEmptyCache) {
  const auto dir = testkit::temp_dir("pipeline_cache");
  vk::PhysicalDeviceProperties props = testkit::context().physical_device().getProperties();
  std::vector<std::uint8_t> header(64, 0xAB);
  const std::uint32_t words[4] = {32, VK_PIPELINE_CACHE_HEADER_VERSION_ONE, props.vendorID, props.deviceID};
  std::memcpy(header.data(), words, sizeof words);
  std::memcpy(header.data() + 16, props.pipelineCacheUUID.data(), VK_UUID_SIZE);
  EXPECT_TRUE(pipeline_cache_header_matches(header, props));
  std::vector<std::uint8_t> other = header;
  other[8] ^= 1;  // another vendor
  EXPECT_FALSE(pipeline_cache_header_matches(other, props));
  other = header;
  other[20] ^= 1;  // another driver build
  EXPECT_FALSE(pipeline_cache_header_matches(other, props));
  EXPECT_FALSE(pipeline_cache_header_matches(std::vector<std::uint8_t>(header.begin(), header.begin() + 31), props));

  const fs::path file = pipeline_cache_file(dir, props);
  EXPECT_EQ(file.parent_path(), dir);
  for (const std::vector<std::uint8_t>& bytes : {other, header, std::vector<std::uint8_t>{1, 2, 3}}) {
    write_file_atomically(file, bytes);
    ContextOptions o;
    o.validation = true;
    o.pipeline_cache_dir = dir;
    Context c(o);
    EXPECT_EQ(c.pipeline_cache().path(), file);
    if (bytes != header) {
      EXPECT_EQ(c.pipeline_cache().loaded_bytes(), 0u) << "only a matching file loads";
    }
    Kernel k = window_kernel(c, "uniform_window", spirv::testing_uniform_window, BindingKind::uniform);
    const std::vector<float> x(256, 1.5f);
    Buffer bx = upload(c, x, "x"), by(c, 256 * 4, "y");
    Commands cmd(c);
    cmd.dispatch(k, {&bx, &by}, std::uint32_t(256), {4, 1, 1});
    cmd.submit_and_wait();
    EXPECT_EQ(by.download<float>(256)[7], 3.0f);
    EXPECT_TRUE(c.take_validation_messages().empty());
  }
  // An in-memory cache reads and writes nothing.
  ContextOptions none;
  none.pipeline_cache_dir.clear();
  Context c(none);
  EXPECT_TRUE(c.pipeline_cache().path().empty());
}

}  // namespace
