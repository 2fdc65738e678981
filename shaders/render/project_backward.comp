#version 450
// Backward of project.comp, one invocation per Gaussian: from the accumulated
// dL/d(mean2d, conic, opacity, colour) of composite_backward to the model parameters.
// Recomputes the forward in the same order and applies its non-smooth parts exactly:
// the 1.3 tan(fov/2) clamp (no x, y gradient through a clamped Jacobian entry), the
// 0.3 px low-pass (a constant), the colour clamp at 0 (no gradient where clamped).
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_control_flow_attributes : require
#include "project_common.glsl"  // bindings 0-7, push block

layout(constant_id = 0) const uint WG = 128;
layout(local_size_x_id = 0) in;

// The forward's records: how many tiles, and the colour (clamped channels are 0).
#if TEXEL_READS
// uint texels, 16 per Projected: a float texel could flush the tile count's bits (a
// denormal as a float) to zero.
layout(binding = 8) uniform usamplerBuffer projected_texels;
uint projected_tiles(uint g) { return texelFetch(projected_texels, 16 * int(g) + 3).x; }
vec3 projected_color(uint g) {
  const int at = 16 * int(g) + 8;
  return uintBitsToFloat(uvec3(texelFetch(projected_texels, at).x, texelFetch(projected_texels, at + 1).x,
                               texelFetch(projected_texels, at + 2).x));
}
#else
layout(std430, binding = 8) readonly buffer Proj { Projected projected[]; };
uint projected_tiles(uint g) { return projected[g].tiles; }
vec3 projected_color(uint g) { return projected[g].color.rgb; }
#endif
FLOAT_INPUT(9, accum_texels, Accum, accum, accum_at)  // 11 per Gaussian
layout(std430, binding = 10) writeonly buffer GPositions { float g_positions[]; };
layout(std430, binding = 11) writeonly buffer GLogScales { float g_log_scales[]; };
layout(std430, binding = 12) writeonly buffer GRotations { vec4 g_rotations[]; };
layout(std430, binding = 13) writeonly buffer GOpacity { float g_opacity_logits[]; };
layout(std430, binding = 14) writeonly buffer GShDc { float g_sh_dc[]; };
layout(std430, binding = 15) writeonly buffer GShRestR { float g_sh_rest_r[]; };
layout(std430, binding = 16) writeonly buffer GShRestG { float g_sh_rest_g[]; };
layout(std430, binding = 17) writeonly buffer GShRestB { float g_sh_rest_b[]; };
layout(std430, binding = 18) writeonly buffer GMean2d { vec2 g_mean2d[]; };  // NDC units
layout(std430, binding = 19) writeonly buffer GMean2dAbs { vec2 g_mean2d_abs[]; };  // NDC units

void write_rest(uint g, uint c, uint k, float v) {
  uint i = g * 15u + (k - 1u);
  if (c == 0u) g_sh_rest_r[i] = v;
  else if (c == 1u) g_sh_rest_g[i] = v;
  else g_sh_rest_b[i] = v;
}

// The SH basis (as project.comp evaluates it, constants included) and its gradient with
// respect to the unnormalised components of dir, for k = 1..15; basis[0] is the DC.
void sh_basis(vec3 dir, out float basis[16], out vec3 dbasis[16]) {
  const float x = dir.x, y = dir.y, z = dir.z;
  const float xx = x * x, yy = y * y, zz = z * z, xy = x * y, yz = y * z, xz = x * z;
  basis[0] = C0;
  dbasis[0] = vec3(0);
  basis[1] = -C1 * y;  dbasis[1] = vec3(0, -C1, 0);
  basis[2] = C1 * z;   dbasis[2] = vec3(0, 0, C1);
  basis[3] = -C1 * x;  dbasis[3] = vec3(-C1, 0, 0);
  basis[4] = C2[0] * xy;                 dbasis[4] = C2[0] * vec3(y, x, 0);
  basis[5] = C2[1] * yz;                 dbasis[5] = C2[1] * vec3(0, z, y);
  basis[6] = C2[2] * (2.0 * zz - xx - yy); dbasis[6] = C2[2] * vec3(-2.0 * x, -2.0 * y, 4.0 * z);
  basis[7] = C2[3] * xz;                 dbasis[7] = C2[3] * vec3(z, 0, x);
  basis[8] = C2[4] * (xx - yy);          dbasis[8] = C2[4] * vec3(2.0 * x, -2.0 * y, 0);
  basis[9] = C3[0] * y * (3.0 * xx - yy);   dbasis[9] = C3[0] * vec3(6.0 * xy, 3.0 * xx - 3.0 * yy, 0);
  basis[10] = C3[1] * xy * z;               dbasis[10] = C3[1] * vec3(yz, xz, xy);
  basis[11] = C3[2] * y * (4.0 * zz - xx - yy);
  dbasis[11] = C3[2] * vec3(-2.0 * xy, 4.0 * zz - xx - 3.0 * yy, 8.0 * yz);
  basis[12] = C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy);
  dbasis[12] = C3[3] * vec3(-6.0 * xz, -6.0 * yz, 6.0 * zz - 3.0 * xx - 3.0 * yy);
  basis[13] = C3[4] * x * (4.0 * zz - xx - yy);
  dbasis[13] = C3[4] * vec3(4.0 * zz - 3.0 * xx - yy, -2.0 * xy, 8.0 * xz);
  basis[14] = C3[5] * z * (xx - yy);        dbasis[14] = C3[5] * vec3(2.0 * xz, -2.0 * yz, xx - yy);
  basis[15] = C3[6] * x * (xx - 3.0 * yy);  dbasis[15] = C3[6] * vec3(3.0 * xx - 3.0 * yy, -6.0 * xy, 0);
}

void main() {
  const uint g = linear_group() * WG + gl_LocalInvocationID.x;
  const uint n = sizes.x, degree = sizes.y;
  if (g >= n) return;
  const uint rest_count = (degree + 1u) * (degree + 1u) - 1u;

  vec3 d_position = vec3(0), d_log_scale = vec3(0), d_dc = vec3(0);
  vec4 d_rotation = vec4(0);
  float d_logit = 0.0;
  vec2 d_mean_ndc = vec2(0), d_mean_abs_ndc = vec2(0);
  vec3 d_rest[15];
  [[unroll]] for (uint k = 0u; k < 15u; ++k) d_rest[k] = vec3(0);

  if (projected_tiles(g) != 0u) {
    const uint acc = 11u * g;
    const vec2 d_mean = vec2(accum_at(acc), accum_at(acc + 1u));
    const vec3 d_conic = vec3(accum_at(acc + 2u), accum_at(acc + 3u), accum_at(acc + 4u));
    const float d_opacity = accum_at(acc + 5u);
    vec3 d_color = vec3(accum_at(acc + 6u), accum_at(acc + 7u), accum_at(acc + 8u));

    // --- the forward, as project.comp computes it ---
    const vec3 p = position(g);
    const mat3 R = transpose(mat3(r0.xyz, r1.xyz, r2.xyz));
    const vec3 pc = R * p + vec3(r0.w, r1.w, r2.w);
    const vec4 q_raw = rotation(g);
    const float q_len = length(q_raw);
    const vec4 q = q_raw / q_len;
    const float w = q.x, x = q.y, y = q.z, z = q.w;  // for dq below
    const mat3 Rq = rotation_matrix(q);
    const vec3 s = exp(log_scale(g));
    const mat3 M = Rq * mat3(s.x, 0, 0, 0, s.y, 0, 0, 0, s.z);
    const mat3 sigma = M * transpose(M);
    const float width = float(sizes.z), height = float(sizes.w);
    const float limx = 1.3 * width / (2.0 * focal.x), limy = 1.3 * height / (2.0 * focal.y);
    const bool clamp_x = abs(pc.x / pc.z) > limx, clamp_y = abs(pc.y / pc.z) > limy;
    const float tx = clamp(pc.x / pc.z, -limx, limx) * pc.z;
    const float ty = clamp(pc.y / pc.z, -limy, limy) * pc.z;
    const float iz = 1.0 / pc.z, iz2 = iz * iz, iz3 = iz2 * iz;
    const vec3 j0 = vec3(focal.x * iz, 0, -focal.x * tx * iz2);
    const vec3 j1 = vec3(0, focal.y * iz, -focal.y * ty * iz2);
    const vec3 t0 = transpose(R) * j0;
    const vec3 t1 = transpose(R) * j1;
    const float a = dot(t0, sigma * t0) + 0.3;
    const float b = dot(t0, sigma * t1);
    const float c = dot(t1, sigma * t1) + 0.3;
    const float det = a * c - b * b;

    // --- conic (c, -b, a) / det -> 2D covariance (a, b, c) ---
    const float id2 = 1.0 / (det * det);
    const float da = id2 * (-c * c * d_conic.x + b * c * d_conic.y - b * b * d_conic.z);
    const float db = id2 * (2.0 * b * c * d_conic.x - (a * c + b * b) * d_conic.y + 2.0 * a * b * d_conic.z);
    const float dc = id2 * (-b * b * d_conic.x + a * b * d_conic.y - a * a * d_conic.z);

    // --- cov2d = T sigma T^T with rows t0, t1 of T = J R ---
    const mat3 d_sigma = da * outerProduct(t0, t0) + 0.5 * db * (outerProduct(t0, t1) + outerProduct(t1, t0)) +
                         dc * outerProduct(t1, t1);
    const vec3 dt0 = 2.0 * da * (sigma * t0) + db * (sigma * t1);
    const vec3 dt1 = db * (sigma * t0) + 2.0 * dc * (sigma * t1);
    const vec3 dj0 = R * dt0, dj1 = R * dt1;

    // --- J(p_cam) and mean2d(p_cam) -> p_cam ---
    // j0.z = -fx tx / z^2 with tx = x (free) or +-limx z (clamped: no x gradient, and
    // then d tx/dz = tx/z).
    vec3 d_pc;
    d_pc.x = d_mean.x * focal.x * iz + (clamp_x ? 0.0 : -focal.x * iz2 * dj0.z);
    d_pc.y = d_mean.y * focal.y * iz + (clamp_y ? 0.0 : -focal.y * iz2 * dj1.z);
    const float dtx_dz = clamp_x ? tx * iz : 0.0, dty_dz = clamp_y ? ty * iz : 0.0;
    d_pc.z = -d_mean.x * focal.x * pc.x * iz2 - d_mean.y * focal.y * pc.y * iz2 - focal.x * iz2 * dj0.x -
             focal.y * iz2 * dj1.y + dj0.z * focal.x * (2.0 * tx * iz3 - dtx_dz * iz2) +
             dj1.z * focal.y * (2.0 * ty * iz3 - dty_dz * iz2);
    d_position = transpose(R) * d_pc;

    // --- sigma = M M^T, M = Rq S ---
    const mat3 dM = 2.0 * d_sigma * M;
    for (int j = 0; j < 3; ++j) d_log_scale[j] = dot(dM[j], Rq[j]) * s[j];
    mat3 dR;  // dR[col][row]
    for (int j = 0; j < 3; ++j) dR[j] = dM[j] * s[j];
    // Rq entries R_ij = Rq[j][i] as functions of the normalised (w, x, y, z).
    const float G00 = dR[0][0], G01 = dR[1][0], G02 = dR[2][0];
    const float G10 = dR[0][1], G11 = dR[1][1], G12 = dR[2][1];
    const float G20 = dR[0][2], G21 = dR[1][2], G22 = dR[2][2];
    const vec4 dq = 2.0 * vec4(-z * G01 + y * G02 + z * G10 - x * G12 - y * G20 + x * G21,
                               y * G01 + z * G02 + y * G10 - 2.0 * x * G11 - w * G12 + z * G20 + w * G21 - 2.0 * x * G22,
                               -2.0 * y * G00 + x * G01 + w * G02 + x * G10 + z * G12 - w * G20 + z * G21 - 2.0 * y * G22,
                               -2.0 * z * G00 - w * G01 + x * G02 + w * G10 - 2.0 * z * G11 + y * G12 + x * G20 + y * G21);
    d_rotation = (dq - q * dot(q, dq)) / q_len;  // through q / |q|

    // --- opacity = sigmoid(logit) ---
    const float opacity = 1.0 / (1.0 + exp(-opacity_logit(g)));
    d_logit = d_opacity * opacity * (1.0 - opacity);

    // --- colour = max(SH(dir) + 0.5, 0), dir = normalise(p - centre) ---
    // A channel the forward clamped (its stored colour is 0) passes no gradient: the
    // forward's own decision, so the two passes cannot disagree near the clamp.
    const vec3 color = projected_color(g);
    for (uint ch = 0u; ch < 3u; ++ch)
      if (!(color[ch] > 0.0)) d_color[ch] = 0.0;
    const vec3 v = p - center_near.xyz;
    const float v_len = length(v);
    const vec3 dir = v / v_len;
    float basis[16];
    vec3 dbasis[16];
    sh_basis(dir, basis, dbasis);
    vec3 d_dir = vec3(0);
    d_dc = C0 * d_color;
    // A fixed trip count, unrolled, with a uniform branch per coefficient: every index of
    // d_rest, basis and dbasis is then a constant, so the arrays stay in registers (a
    // runtime bound left them indexed, which CPU drivers do through memory).
    [[unroll]] for (uint k = 1u; k <= 15u; ++k) {
      if (k > rest_count) break;
      d_rest[k - 1u] = basis[k] * d_color;
      d_dir += dot(d_color, vec3(rest(g, 0u, k), rest(g, 1u, k), rest(g, 2u, k))) * dbasis[k];
    }
    d_position += (d_dir - dir * dot(dir, d_dir)) / v_len;

    d_mean_ndc = d_mean * (0.5 * vec2(width, height));
    d_mean_abs_ndc = vec2(accum_at(acc + 9u), accum_at(acc + 10u)) * (0.5 * vec2(width, height));
  }

  for (int i = 0; i < 3; ++i) {
    g_positions[3 * g + i] = d_position[i];
    g_log_scales[3 * g + i] = d_log_scale[i];
    g_sh_dc[3 * g + i] = d_dc[i];
  }
  g_rotations[g] = d_rotation;
  g_opacity_logits[g] = d_logit;
  [[unroll]] for (uint k = 1u; k <= 15u; ++k)
    [[unroll]] for (uint ch = 0u; ch < 3u; ++ch) write_rest(g, ch, k, d_rest[k - 1u][ch]);
  g_mean2d[g] = d_mean_ndc;
  g_mean2d_abs[g] = d_mean_abs_ndc;
}
