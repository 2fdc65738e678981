#version 450
// Which Gaussians the forward pass draws (3DGS: radii > 0), for the densification
// statistics: the culling tests of shaders/render/project.comp (near plane, degenerate
// 2-D covariance, empty tile rectangle) without the colour. Keep the two in step.
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "splat_common.glsl"

layout(constant_id = 0) const uint WG = 128;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Positions { float positions[]; };
layout(std430, binding = 1) readonly buffer LogScales { float log_scales[]; };
layout(std430, binding = 2) readonly buffer Rotations { vec4 rotations[]; };  // w x y z
layout(std430, binding = 3) writeonly buffer Visible { uint visible[]; };

layout(push_constant) uniform Push {
  vec4 r0;  // rows of R (world -> camera) with t in w
  vec4 r1;
  vec4 r2;
  vec4 focal;   // fx, fy, cx, cy
  uvec4 sizes;  // n, unused, width, height
  float near;
};

bool drawn(uint g) {
  const vec3 p = vec3(positions[3 * g], positions[3 * g + 1], positions[3 * g + 2]);
  const mat3 R = transpose(mat3(r0.xyz, r1.xyz, r2.xyz));
  const vec3 pc = R * p + vec3(r0.w, r1.w, r2.w);
  if (pc.z <= near) return false;
  vec4 q = rotations[g];
  q /= length(q);
  const float w = q.x, x = q.y, y = q.z, z = q.w;
  const mat3 Rq = transpose(mat3(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                                 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                                 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)));
  const vec3 s = exp(vec3(log_scales[3 * g], log_scales[3 * g + 1], log_scales[3 * g + 2]));
  const mat3 M = Rq * mat3(s.x, 0, 0, 0, s.y, 0, 0, 0, s.z);
  const mat3 sigma = M * transpose(M);
  const float width = float(sizes.z), height = float(sizes.w);
  const float limx = 1.3 * width / (2.0 * focal.x), limy = 1.3 * height / (2.0 * focal.y);
  const float tx = clamp(pc.x / pc.z, -limx, limx) * pc.z;
  const float ty = clamp(pc.y / pc.z, -limy, limy) * pc.z;
  const float iz = 1.0 / pc.z;
  const vec3 j0 = vec3(focal.x * iz, 0, -focal.x * tx * iz * iz);
  const vec3 j1 = vec3(0, focal.y * iz, -focal.y * ty * iz * iz);
  const vec3 t0 = transpose(R) * j0;
  const vec3 t1 = transpose(R) * j1;
  const float a = dot(t0, sigma * t0) + 0.3;
  const float b = dot(t0, sigma * t1);
  const float c = dot(t1, sigma * t1) + 0.3;
  const float det = a * c - b * b;
  if (!(det > 0.0)) return false;
  const vec2 mean = vec2(focal.x * pc.x * iz + focal.z - 0.5, focal.y * pc.y * iz + focal.w - 0.5);
  const float mid = 0.5 * (a + c);
  const float lambda = mid + sqrt(max(0.1, mid * mid - det));
  const float radius = ceil(3.0 * sqrt(lambda));
  const ivec2 grid = ivec2((sizes.z + TILE - 1) / TILE, (sizes.w + TILE - 1) / TILE);
  const vec2 gridf = vec2(grid) + 1.0;
  const ivec2 lo = min(grid, max(ivec2(0), ivec2(clamp((mean - radius) / float(TILE), vec2(-1.0), gridf))));
  const ivec2 hi = min(grid, max(ivec2(0), ivec2(clamp((mean + radius + float(TILE - 1)) / float(TILE), vec2(-1.0), gridf))));
  return (hi.x - lo.x) * (hi.y - lo.y) > 0;
}

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  if (g >= sizes.x) return;
  visible[g] = drawn(g) ? 1u : 0u;
}
