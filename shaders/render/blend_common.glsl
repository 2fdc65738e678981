// The alpha one Gaussian contributes at one pixel, shared by composite.comp and
// composite_backward*.comp so that both make bit-identical skip decisions (`precise`: no
// contraction into FMAs, which a compiler could choose differently in each shader).
#ifndef SPLATPOSE_BLEND_COMMON_GLSL
#define SPLATPOSE_BLEND_COMMON_GLSL

// d = mean - pixel; conic (a, b, c) in xyz, opacity in w. Returns 0 where the pixel skips
// the Gaussian (power > 0, or alpha < 1/255), else min(0.99, opacity G), G = exp(power).
float splat_alpha(vec2 d, vec4 conic_opacity, out float G) {
  precise float power = -0.5 * (conic_opacity.x * d.x * d.x + conic_opacity.z * d.y * d.y) -
                        conic_opacity.y * d.x * d.y;
  G = 0.0;
  // power < ln(1/255) means alpha < 1/255 whatever the opacity (<= 1): skip before
  // exp(). This is the common case for small Gaussians and changes no result.
  if (power > 0.0 || power < -5.5452) return 0.0;
  G = exp(power);
  precise float alpha = min(0.99, conic_opacity.w * G);
  return alpha < 1.0 / 255.0 ? 0.0 : alpha;
}

#endif
