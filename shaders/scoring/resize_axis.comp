#version 450
// Resizes planes along one axis (x = 0, y = 1); a 2-D resize is an x pass then a y pass.
// Shrinking by s = in/out: triangle filter widened by s (antialiased bilinear, PyTorch
// antialias=True / PIL): taps j in [floor(c - s + 0.5), floor(c + s + 0.5)) with
// c = (d + 0.5) s, weight max(0, 1 - |j + 0.5 - c| / s), normalised over in-range taps.
// Same size or growing: bilinear, align_corners = false, source index clamped at 0.
// Input element (p, y, x) lives at (p / div) * s_q + (p % div) * s_r + y * sy + x * sx,
// which reads both interleaved HWC images and CHW planes; output is planar.
// Grid: x = output column (workgroups along x), y = output row, z = plane, so the row
// and the plane are workgroup-uniform and no invocation splits a linear index: CPU
// drivers run a vector integer division lane by lane (x86 has none).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { float src[]; };
layout(std430, binding = 1) buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  uint in_h, in_w, out_len, axis;
  uint div, s_q, s_r, sy;
  uint sx, accumulate;
};

void main() {
  const uint ow = axis == 0u ? out_len : in_w;
  const uint x = gl_WorkGroupID.x * WG + gl_LocalInvocationID.x, y = gl_WorkGroupID.y, p = gl_WorkGroupID.z;
  if (x >= ow) return;
  const uint oh = axis == 0u ? in_h : out_len;
  const uint i = (p * oh + y) * ow + x;
  const uint pq = div_small(p, div), base = pq * s_q + (p - pq * div) * s_r;
  const uint n_in = axis == 0u ? in_w : in_h;
  const uint d = axis == 0u ? x : y;
  // Positions in half-pixel units with integer numerators: exact, so the taps and
  // weights match the host reference (scoring/resize.cpp) to one rounding.
  const int n = int(n_in), m = int(out_len), di = int(d);
  float v;
  if (m < n) {
    const int lo_num = (2 * di - 1) * n + m;  // negative only where the window starts before 0
    const int lo = lo_num < 0 ? 0 : int(div_small(uint(lo_num), uint(2 * m)));
    const int hi = min(int(div_small(uint((2 * di + 3) * n + m), uint(2 * m))), n);
    const float inv = 1.0 / float(2 * n);
    float acc = 0.0, wsum = 0.0;
    for (int j = lo; j < hi; ++j) {
      const float wj = max(0.0, 1.0 - float(abs((2 * j + 1) * m - (2 * di + 1) * n)) * inv);
      acc += wj * src[base + (axis == 0u ? y * sy + uint(j) * sx : uint(j) * sy + x * sx)];
      wsum += wj;
    }
    v = acc / wsum;
  } else {
    const int num = max((2 * di + 1) * n - m, 0);
    const uint i0 = min(div_small(uint(num), uint(2 * m)), n_in - 1u), i1 = min(i0 + 1u, n_in - 1u);
    const float t = i0 == n_in - 1u ? 0.0 : float(num - 2 * m * int(i0)) / float(2 * m);
    const float v0 = src[base + (axis == 0u ? y * sy + i0 * sx : i0 * sy + x * sx)];
    const float v1 = src[base + (axis == 0u ? y * sy + i1 * sx : i1 * sy + x * sx)];
    v = v0 + (v1 - v0) * t;
  }
  dst[i] = accumulate != 0u ? dst[i] + v : v;
}
