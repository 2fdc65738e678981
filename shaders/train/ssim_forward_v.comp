#version 450
// SSIM, step 2: blur along columns, the SSIM map, and its partial derivatives with
// respect to the three blurred quantities that depend on the render x:
//   mu_x = G*x, E_xx = G*(x^2), E_xy = G*(x y)   (G = the 2-D window, * = convolution)
// scaled by d loss / d S = -lambda / N. The gradient with respect to x then is
//   G*dmu + 2 x G*dExx + y G*dExy  (the window is symmetric, so G^T = G), see loss_grad.
// Each workgroup also writes its sums of |x - y|, (x - y)^2 and S for loss_reduce.
// One invocation per RUN consecutive pixels of a column of one channel.
#extension GL_GOOGLE_include_directive : require
#include "loss_common.glsl"

FLOAT_INPUT(0, render_texels, Render, render, render_at)
FLOAT_INPUT(1, target_texels, Target, target, target_at)
FLOAT_INPUT(2, blurred_texels, Blurred, blurred, blurred_at)  // 15 planes (ssim_forward_h)
layout(std430, binding = 3) writeonly buffer Deriv { float deriv[]; };     // 9 planes: q*3 + c
layout(std430, binding = 4) writeonly buffer Partials { vec4 partials[]; };  // per workgroup

shared vec3 s_sum[WG];

void main() {
  const uint hw = width * height, runs = (height + RUN - 1u) / RUN;
  const uint group = linear_group();
  const uint t = gl_LocalInvocationID.x;
  const uint i = group * WG + t;  // = (c * runs + run) * width + col
  vec3 mine = vec3(0);  // |x - y|, (x - y)^2, S summed over the run
  if (i < 3u * runs * width) {
    const uint c = i / (runs * width), row0 = ((i / width) % runs) * RUN, col = i % width;
    float v[5][SPAN];
    [[unroll]] for (uint k = 0; k < SPAN; ++k) {
      const int rr = int(row0 + k) - int(HALF);
      const bool inside = rr >= 0 && rr < int(height);
      const uint j = inside ? c * hw + uint(rr) * width + col : 0u;
      [[unroll]] for (uint q = 0; q < 5u; ++q) v[q][k] = inside ? blurred_at(q * 3u * hw + j) : 0.0;
    }
    [[unroll]] for (uint o = 0; o < RUN; ++o) {
      const uint row = row0 + o;
      if (row >= height) break;
      float s[5] = float[](0, 0, 0, 0, 0);
      [[unroll]] for (uint k = 0; k < TAPS; ++k)
        [[unroll]] for (uint q = 0; q < 5u; ++q) s[q] += weights[k] * v[q][o + k];
      const float m1 = s[0], m2 = s[1];
      const float s11 = s[2] - m1 * m1, s22 = s[3] - m2 * m2, s12 = s[4] - m1 * m2;
      const float A = 2.0 * m1 * m2 + C1, B = 2.0 * s12 + C2;
      const float Cc = m1 * m1 + m2 * m2 + C1, D = s11 + s22 + C2;
      const float inv = 1.0 / (Cc * D);
      const float S = A * B * inv;
      const float d_mu = (2.0 * m2 * (B - A) - 2.0 * m1 * S * (D - Cc)) * inv;
      const float d_exx = -S / D;
      const float d_exy = 2.0 * A * inv;
      const uint pix = row * width + col, out_i = c * hw + pix;
      deriv[out_i] = scale_ssim * d_mu;
      deriv[3u * hw + out_i] = scale_ssim * d_exx;
      deriv[6u * hw + out_i] = scale_ssim * d_exy;
      const float d = render_at(3u * pix + c) - target_at(3u * pix + c);
      mine += vec3(abs(d), d * d, S);
    }
  }
  // Tree sum in shared memory: deterministic for a given size and workgroup size.
  s_sum[t] = mine;
  barrier();
  for (uint step = WG / 2u; step > 0u; step >>= 1) {
    if (t < step) s_sum[t] += s_sum[t + step];
    barrier();
  }
  if (t == 0u) partials[group] = vec4(s_sum[0], 0);
}
