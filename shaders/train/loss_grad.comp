#version 450
// d loss / d render, interleaved like the render: the L1 term (sign(x - y), 0 where equal,
// as torch's abs) plus the SSIM term from the row-blurred derivative planes, blurred here
// along columns: G*dmu + 2 x G*dExx + y G*dExy (see ssim_forward_v).
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "loss_common.glsl"

layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Render { float render[]; };
layout(std430, binding = 1) readonly buffer Target { float target[]; };
layout(std430, binding = 2) readonly buffer Deriv { float deriv[]; };  // 9 planes, blurred along rows
layout(std430, binding = 3) writeonly buffer Grad { float grad[]; };   // H*W*3 interleaved

void main() {
  const uint hw = width * height;
  const uint i = linear_group() * WG + gl_LocalInvocationID.x;
  if (i >= 3u * hw) return;
  const uint c = i / hw, pix = i % hw, row = pix / width, col = pix % width;
  vec3 g = vec3(0);
  for (uint k = 0; k < TAPS; ++k) {
    const int rr = int(row) + int(k) - int(HALF);
    if (rr < 0 || rr >= int(height)) continue;
    const uint j = c * hw + uint(rr) * width + col;
    g += weights[k] * vec3(deriv[j], deriv[3u * hw + j], deriv[6u * hw + j]);
  }
  const float x = render[3u * pix + c], y = target[3u * pix + c];
  grad[3u * pix + c] = scale_l1 * sign(x - y) + g.x + 2.0 * x * g.y + y * g.z;
}
