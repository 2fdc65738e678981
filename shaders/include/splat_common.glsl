// Conventions shared by the Gaussian-splatting passes; they mirror
// splat/reference_rasterizer.cpp, which the tests compare against.
#ifndef SPLATPOSE_SPLAT_COMMON_GLSL
#define SPLATPOSE_SPLAT_COMMON_GLSL

const uint TILE = 16;
// The alpha-cut box's widening, splat::kExtentMargin (reference_rasterizer.hpp).
const float EXTENT_MARGIN = 1.01;

// One projected Gaussian (64 bytes, so 2 M fit in a 128 MiB binding).
struct Projected {
  vec2 mean;           // pixel coordinates, pixel (i, j) sampled at (i, j)
  float depth;         // view-space z
  uint tiles;          // tiles its rectangle touches (0 = nothing to blend)
  vec4 conic_opacity;  // inverse 2D covariance (a, b, c) and opacity
  vec4 color;          // rgb (SH + 0.5 clamped at 0); w: reach, max of the alpha-cut box's half-sizes (px)
  uvec4 rect;          // tile rectangle [x0, x1) x [y0, y1)
};

#endif
