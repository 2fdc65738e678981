// What one load and one store cost through each descriptor type on this device: the same
// kernel (y[i] = x[i] + ... + x[i+3], shaders/testing/access_common.glsl) reading a storage
// buffer or a float texel buffer, writing a storage buffer or a float image buffer. On
// lavapipe the storage-buffer paths compile to loops over the SIMD lanes; the numbers here
// are why the CPU-driver kernels read texels (and why they still write storage buffers:
// an image store is no cheaper). GPU ms per pass.
//   build/tests/bench/bench_engine [elements=4194304] [repeats=5]
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include <tests/shaders/spirv.hpp>

#include "engine/vk/commands.hpp"

using namespace splatpose;
using namespace splatpose::gpu;

int main(int argc, char** argv) {
  const std::uint32_t n = argc > 1 ? std::uint32_t(std::strtoul(argv[1], nullptr, 10)) : 4u << 20;
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 5;
  Context ctx;
  struct Path {
    const char* name;
    Kernel kernel;
    std::uint32_t elements;  // floats or vec4s
  };
  const std::uint32_t n4 = n / 4;
  std::vector<Path> paths;
  using enum BindingKind;
  auto path = [&](const char* label, const char* name, std::span<const std::uint32_t> spirv, BindingKind in,
                  BindingKind out, std::uint32_t elements) {
    paths.push_back({label, Kernel(ctx, {.name = name, .spirv = spirv, .bindings = {in, out}, .push_bytes = 4}), elements});
  };
  path("float: storage -> storage", "access_ssbo", spirv::testing_access_ssbo, storage, storage, n);
  path("float: texel -> storage", "access_texel", spirv::testing_access_texel, texel_float, storage, n);
  path("float: texel -> image", "access_image", spirv::testing_access_image, texel_float, image_float, n);
  path("vec4: storage -> storage", "access4_ssbo", spirv::testing_access4_ssbo, storage, storage, n4);
  path("vec4: texel -> storage", "access4_texel", spirv::testing_access4_texel, texel_vec4, storage, n4);
  path("vec4: texel -> image", "access4_image", spirv::testing_access4_image, texel_vec4, image_vec4, n4);
  path("vec4: image -> image", "access4_imageload", spirv::testing_access4_imageload, image_vec4, image_vec4, n4);
  Buffer x(ctx, std::size_t(n) * 4, "x"), y(ctx, std::size_t(n) * 4, "y");
  x.upload(std::vector<float>(n, 1.0f));
  std::printf("access paths over %u floats (%u vec4s): 4 loads + 1 store per element (device: %s); GPU ms per pass\n",
              n, n4, ctx.info().name.c_str());
  Commands cmd(ctx);
  for (int r = 0; r < repeats; ++r)
    for (Path& p : paths) {
      cmd.stage(p.name);
      cmd.dispatch(p.kernel, {&x, &y}, p.elements, groups_1d(ceil_div(p.elements, 64), ctx.info()));
      cmd.submit_and_wait();
      if (r == 0) continue;  // the first pass of each kernel includes its JIT compile
      std::printf("  %-26s %8.2f ms\n", p.name, cmd.stage_times().at(0).ms);
    }
  return 0;
}
