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
  paths.push_back({"float: storage -> storage", Kernel(ctx, {"access_ssbo", spirv::testing_access_ssbo, 2, 4, {}}), n});
  paths.push_back({"float: texel -> storage",
                   Kernel(ctx, {"access_texel", spirv::testing_access_texel, 2, 4, {}, 0, 1u, 0, 1u}), n});
  paths.push_back({"float: texel -> image",
                   Kernel(ctx, {"access_image", spirv::testing_access_image, 2, 4, {}, 0, 1u, 2u, 3u}), n});
  paths.push_back({"vec4: storage -> storage", Kernel(ctx, {"access4_ssbo", spirv::testing_access4_ssbo, 2, 4, {}}), n4});
  paths.push_back({"vec4: texel -> storage",
                   Kernel(ctx, {"access4_texel", spirv::testing_access4_texel, 2, 4, {}, 0, 1u}), n4});
  paths.push_back({"vec4: texel -> image",
                   Kernel(ctx, {"access4_image", spirv::testing_access4_image, 2, 4, {}, 0, 1u, 2u}), n4});
  paths.push_back({"vec4: image -> image",
                   Kernel(ctx, {"access4_imageload", spirv::testing_access4_imageload, 2, 4, {}, 0, 0, 3u}), n4});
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
