#version 450
// Per Gaussian: view transform, near-plane cull, EWA projection with the 0.3 px low-pass,
// tile rectangle (3DGS's, cut to where alpha can reach 1/255), view-dependent SH colour.
#extension GL_GOOGLE_include_directive : require
#include "project_common.glsl"  // bindings 0-7, push block

layout(constant_id = 0) const uint WG = 128;
layout(local_size_x_id = 0) in;

layout(std430, binding = 8) writeonly buffer Out { Projected projected[]; };
layout(std430, binding = 9) writeonly buffer Tiles { uint tiles_touched[]; };
// 1 where 3DGS's own rectangle is not empty (its radii > 0): the densification statistics
// count the view then, even where the cut below leaves no tile.
layout(std430, binding = 10) writeonly buffer Visible { uint visible[]; };

vec3 sh_color(uint g, vec3 dir, uint degree) {
  vec3 result = C0 * sh_dc_color(g);
  if (degree == 0u) return max(result + 0.5, 0.0);
  for (uint c = 0; c < 3u; ++c) {
    float x = dir.x, y = dir.y, z = dir.z;
    float v = -C1 * y * rest(g, c, 1) + C1 * z * rest(g, c, 2) - C1 * x * rest(g, c, 3);
    if (degree > 1u) {
      float xx = x * x, yy = y * y, zz = z * z, xy = x * y, yz = y * z, xz = x * z;
      v += C2[0] * xy * rest(g, c, 4) + C2[1] * yz * rest(g, c, 5) + C2[2] * (2.0 * zz - xx - yy) * rest(g, c, 6) +
           C2[3] * xz * rest(g, c, 7) + C2[4] * (xx - yy) * rest(g, c, 8);
      if (degree > 2u) {
        v += C3[0] * y * (3.0 * xx - yy) * rest(g, c, 9) + C3[1] * xy * z * rest(g, c, 10) +
             C3[2] * y * (4.0 * zz - xx - yy) * rest(g, c, 11) + C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy) * rest(g, c, 12) +
             C3[4] * x * (4.0 * zz - xx - yy) * rest(g, c, 13) + C3[5] * z * (xx - yy) * rest(g, c, 14) +
             C3[6] * x * (xx - 3.0 * yy) * rest(g, c, 15);
      }
    }
    result[c] += v;
  }
  return max(result + 0.5, 0.0);
}

// No tiles to blend. `visible`: 3DGS still counts it (its rectangle is on screen, but it
// is nowhere bright enough to blend).
void cull(uint g, bool visible_to_3dgs) {
  tiles_touched[g] = 0u;
  projected[g].tiles = 0u;
  visible[g] = visible_to_3dgs ? 1u : 0u;
}

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  const uint n = sizes.x;
  if (g >= n) return;
  const vec3 p = position(g);
  const mat3 R = transpose(mat3(r0.xyz, r1.xyz, r2.xyz));  // GLSL matrices are column-major
  const vec3 pc = R * p + vec3(r0.w, r1.w, r2.w);
  if (pc.z <= center_near.w) {
    cull(g, false);
    return;
  }

  // World covariance Sigma = M M^T with M = R(q) S.
  const vec4 q = rotation(g);
  const mat3 Rq = rotation_matrix(q / length(q));
  const vec3 s = exp(log_scale(g));
  const mat3 M = Rq * mat3(s.x, 0, 0, 0, s.y, 0, 0, 0, s.z);
  const mat3 sigma = M * transpose(M);

  // EWA: Jacobian of the projection at the (clamped) view direction.
  const float width = float(sizes.z), height = float(sizes.w);
  const float limx = 1.3 * width / (2.0 * focal.x), limy = 1.3 * height / (2.0 * focal.y);
  const float tx = clamp(pc.x / pc.z, -limx, limx) * pc.z;
  const float ty = clamp(pc.y / pc.z, -limy, limy) * pc.z;
  const float iz = 1.0 / pc.z;
  // Rows of J: (fx/z, 0, -fx tx/z^2), (0, fy/z, -fy ty/z^2).
  const vec3 j0 = vec3(focal.x * iz, 0, -focal.x * tx * iz * iz);
  const vec3 j1 = vec3(0, focal.y * iz, -focal.y * ty * iz * iz);
  const vec3 t0 = transpose(R) * j0;  // rows of T = J R
  const vec3 t1 = transpose(R) * j1;
  const float a = dot(t0, sigma * t0) + 0.3;
  const float b = dot(t0, sigma * t1);
  const float c = dot(t1, sigma * t1) + 0.3;
  const float det = a * c - b * b;
  if (!(det > 0.0)) {
    cull(g, false);
    return;
  }
  const vec3 conic = vec3(c, -b, a) / det;

  const vec2 mean = vec2(focal.x * pc.x * iz + focal.z - 0.5, focal.y * pc.y * iz + focal.w - 0.5);
  const float mid = 0.5 * (a + c);
  const float lambda = mid + sqrt(max(0.1, mid * mid - det));
  const float radius = ceil(3.0 * sqrt(lambda));
  const ivec2 grid = ivec2((sizes.z + TILE - 1) / TILE, (sizes.w + TILE - 1) / TILE);
  // 3DGS's rectangle (getRect). Truncation toward zero, as the reference's int() does;
  // clamped first, because converting a float outside the int range is undefined.
  const vec2 gridf = vec2(grid) + 1.0;
  ivec2 lo = min(grid, max(ivec2(0), ivec2(clamp((mean - radius) / float(TILE), vec2(-1.0), gridf))));
  ivec2 hi = min(grid, max(ivec2(0), ivec2(clamp((mean + radius + float(TILE - 1)) / float(TILE), vec2(-1.0), gridf))));
  if (hi.x <= lo.x || hi.y <= lo.y) {
    cull(g, false);
    return;
  }
  // Cut to the tiles of the box outside which opacity exp(power) < 1/255, the composite's
  // cut (reference_rasterizer.hpp, "extent"): same image, fewer intersections. The box
  // is widened by EXTENT_MARGIN: the composite tests the float conic, whose det loses
  // bits to cancellation. NaN (a NaN logit mid-training) fails the test and is culled.
  const float opacity = 1.0 / (1.0 + exp(-opacity_logit(g)));
  const vec2 extent = EXTENT_MARGIN * sqrt(2.0 * log(255.0 * opacity)) * sqrt(vec2(a, c));
  if (!(255.0 * opacity >= 1.0 && extent.x >= 0.0 && extent.y >= 0.0)) {
    cull(g, true);
    return;
  }
  lo = max(lo, ivec2(clamp(floor((mean - extent) / float(TILE)), vec2(-1.0), vec2(grid))));
  hi = min(hi, ivec2(clamp(floor((mean + extent) / float(TILE)), vec2(-1.0), vec2(grid))) + 1);
  if (hi.x <= lo.x || hi.y <= lo.y) {
    cull(g, true);
    return;
  }
  const uint tiles = uint((hi.x - lo.x) * (hi.y - lo.y));

  const vec3 dir = normalize(p - center_near.xyz);
  Projected o;
  o.mean = mean;
  o.depth = pc.z;
  o.tiles = tiles;
  o.conic_opacity = vec4(conic, opacity);
  o.color = vec4(sh_color(g, dir, sizes.y), max(extent.x, extent.y));
  o.rect = uvec4(lo.x, hi.x, lo.y, hi.y);
  projected[g] = o;
  tiles_touched[g] = tiles;
  visible[g] = 1u;
}
