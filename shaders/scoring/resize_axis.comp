#version 450
// Resizes planes along one axis (x = 0, y = 1); a 2-D resize is an x pass then a y pass.
// Shrinking by s = in/out: triangle filter widened by s (antialiased bilinear, PyTorch
// antialias=True / PIL): taps j in [floor(c - s + 0.5), floor(c + s + 0.5)) with
// c = (d + 0.5) s, weight max(0, 1 - |j + 0.5 - c| / s), normalised over in-range taps.
// Same size or growing: bilinear, align_corners = false, source index clamped at 0.
// Input element (p, y, x) lives at (p / div) * s_q + (p % div) * s_r + y * sy + x * sx,
// which reads both interleaved HWC images and CHW planes; output is planar.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer In { float src[]; };
layout(std430, binding = 1) buffer Out { float dst[]; };
layout(push_constant) uniform Push {
  uint in_h, in_w, out_len, axis;
  uint div, s_q, s_r, sy;
  uint sx, accumulate, count;
};

int floor_div(int a, int b) { return a >= 0 ? a / b : -((-a + b - 1) / b); }

float load(uint p, uint y, uint x) { return src[(p / div) * s_q + (p % div) * s_r + y * sy + x * sx]; }

void main() {
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i >= count) return;
  const uint ow = axis == 0u ? out_len : in_w;
  const uint oh = axis == 0u ? in_h : out_len;
  const uint x = i % ow, y = (i / ow) % oh, p = i / (ow * oh);
  const uint n_in = axis == 0u ? in_w : in_h;
  const uint d = axis == 0u ? x : y;
  // Positions in half-pixel units with integer numerators: exact, so the taps and
  // weights match the host reference (scoring/resize.cpp) to one rounding.
  const int n = int(n_in), m = int(out_len), di = int(d);
  float v;
  if (m < n) {
    const int lo = max(floor_div((2 * di - 1) * n + m, 2 * m), 0);
    const int hi = min(floor_div((2 * di + 3) * n + m, 2 * m), n);
    const float inv = 1.0 / float(2 * n);
    float acc = 0.0, wsum = 0.0;
    for (int j = lo; j < hi; ++j) {
      const float wj = max(0.0, 1.0 - float(abs((2 * j + 1) * m - (2 * di + 1) * n)) * inv);
      acc += wj * (axis == 0u ? load(p, y, uint(j)) : load(p, uint(j), x));
      wsum += wj;
    }
    v = acc / wsum;
  } else {
    const int num = max((2 * di + 1) * n - m, 0);
    const uint i0 = min(uint(num / (2 * m)), n_in - 1u), i1 = min(i0 + 1u, n_in - 1u);
    const float t = i0 == n_in - 1u ? 0.0 : float(num - 2 * m * int(i0)) / float(2 * m);
    const float v0 = axis == 0u ? load(p, y, i0) : load(p, i0, x);
    const float v1 = axis == 0u ? load(p, y, i1) : load(p, i1, x);
    v = v0 + (v1 - v0) * t;
  }
  dst[i] = accumulate != 0u ? dst[i] + v : v;
}
