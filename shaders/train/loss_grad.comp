#version 450
// d loss / d render, interleaved like the render: the L1 term (sign(x - y), 0 where equal,
// as torch's abs) plus the SSIM term from the row-blurred derivative planes, blurred here
// along columns: G*dmu + 2 x G*dExx + y G*dExy (see ssim_forward_v). One invocation per
// RUN consecutive pixels of a column of one channel.
#extension GL_GOOGLE_include_directive : require
#include "loss_common.glsl"

FLOAT_INPUT(0, render_texels, Render, render, render_at)
FLOAT_INPUT(1, target_texels, Target, target, target_at)
FLOAT_INPUT(2, deriv_texels, Deriv, deriv, deriv_at)  // 9 planes, blurred along rows
layout(std430, binding = 3) writeonly buffer Grad { float grad[]; };   // H*W*3 interleaved

void main() {
  const uint hw = width * height, runs = (height + RUN - 1u) / RUN;
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;  // = (c * runs + run) * width + col
  if (i >= 3u * runs * width) return;
  const uint c = i / (runs * width), row0 = ((i / width) % runs) * RUN, col = i % width;
  vec3 v[SPAN];
  [[unroll]] for (uint k = 0; k < SPAN; ++k) {
    const int rr = int(row0 + k) - int(HALF);
    const bool inside = rr >= 0 && rr < int(height);
    const uint j = inside ? c * hw + uint(rr) * width + col : 0u;
    v[k] = inside ? vec3(deriv_at(j), deriv_at(3u * hw + j), deriv_at(6u * hw + j)) : vec3(0);
  }
  [[unroll]] for (uint o = 0; o < RUN; ++o) {
    const uint row = row0 + o;
    if (row >= height) break;
    vec3 g = vec3(0);
    [[unroll]] for (uint k = 0; k < TAPS; ++k) g += weights[k] * v[o + k];
    const uint pix = row * width + col;
    const float x = render_at(3u * pix + c), y = target_at(3u * pix + c);
    grad[3u * pix + c] = scale_l1 * sign(x - y) + g.x + 2.0 * x * g.y + y * g.z;
  }
}
