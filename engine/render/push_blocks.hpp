#pragma once
// Push blocks the forward and backward passes share, in the shaders' layout: the view of
// the projection passes (project.comp, project_backward.comp) and the frame of the
// compositing passes (composite.comp, composite_backward.comp).
#include <cstddef>
#include <cstdint>

#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/vk/kernel.hpp"

namespace splatpose::render {

struct ViewPush {
  float r0[4], r1[4], r2[4];  // rows of R (world -> camera), t in the last element
  float center_near[4];       // camera centre (world), near plane
  float focal[4];             // fx, fy, cx, cy
  std::uint32_t sizes[4];     // Gaussians, SH degree, width, height
};

// Bytes of one Projected record (splat_common.glsl), per Gaussian.
inline constexpr std::size_t kProjectedBytes = 64;

// The model's bindings 0-7 of the projection kernels (project.comp, project_backward.comp;
// project_common.glsl), DeviceModel's attributes in order. Their TEXEL_READS variants
// read them as float texels, except the rotations (binding 2), one vec4 each. `bindings`
// in all, those after the model's storage buffers.
inline std::vector<gpu::BindingKind> model_bindings(bool texels, std::size_t bindings) {
  std::vector<gpu::BindingKind> b = gpu::storage_buffers(bindings);
  if (texels)
    for (std::size_t i = 0; i < 8; ++i) b[i] = i == 2 ? gpu::BindingKind::texel_vec4 : gpu::BindingKind::texel_float;
  return b;
}

// Pixels per invocation (a column of the 16x16 tile) of the CPU-driver compositing
// kernels, forward (composite_direct.comp) and backward (composite_backward.comp); their
// ROWS specialisation constant. 16 (the whole column, two subgroups of 8 per tile on
// llvmpipe) halves the per-Gaussian loads, skips and reductions per pixel against 8;
// bench_train measured the backward composite 6-30 % faster (render/README.md).
inline constexpr std::uint32_t kDirectRows = 16;

struct CompositePush {
  float background[4];
  std::uint32_t sizes[4];  // width, height, tiles across, unused
};

inline ViewPush make_view_push(const Intrinsics& k, const Pose& pose, float near, std::uint32_t gaussians, int sh_degree) {
  ViewPush p{};
  for (int c = 0; c < 3; ++c) {
    p.r0[c] = float(pose.R(0, c));
    p.r1[c] = float(pose.R(1, c));
    p.r2[c] = float(pose.R(2, c));
  }
  p.r0[3] = float(pose.t.x());
  p.r1[3] = float(pose.t.y());
  p.r2[3] = float(pose.t.z());
  const Eigen::Vector3d center = pose.center();
  for (int c = 0; c < 3; ++c) p.center_near[c] = float(center[c]);
  p.center_near[3] = near;
  p.focal[0] = float(k.fx);
  p.focal[1] = float(k.fy);
  p.focal[2] = float(k.cx);
  p.focal[3] = float(k.cy);
  p.sizes[0] = gaussians;
  p.sizes[1] = std::uint32_t(sh_degree);
  p.sizes[2] = std::uint32_t(k.width);
  p.sizes[3] = std::uint32_t(k.height);
  return p;
}

}  // namespace splatpose::render
