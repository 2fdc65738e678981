// Shared helpers for every compute shader.
#ifndef SPLATPOSE_COMMON_GLSL
#define SPLATPOSE_COMMON_GLSL

// Linear workgroup index of a dispatch split over x and y by groups_1d() (engine/commands.hpp).
uint linear_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }

// a + b, or 0xffffffff where that would wrap: a sum that saturates says it overflowed.
uint saturating_add(uint a, uint b) {
  const uint s = a + b;
  return s < a ? 0xffffffffu : s;
}

// a / b for a < 2^24, b > 0 and a quotient below 2^21 (pixel, row and plane indices),
// without an integer division: CPU drivers (lavapipe) run a vector one lane by lane,
// since x86 has none, and it cost more than the loads in the scoring kernels. The float
// quotient (division to 2.5 ulp in Vulkan) is within one of the true one; one correction
// step makes it exact.
uint div_small(uint a, uint b) {
  uint q = uint(float(a) / float(b));
  if (q * b > a) --q;
  else if ((q + 1u) * b <= a) ++q;
  return q;
}

// TEXEL_READS (0 or 1; a kernel variant switch, shaders/CMakeLists.txt): 1 in the
// variants for CPU drivers, which read their inputs as uniform texel buffers: on llvmpipe
// a texel fetch is a gather, a storage-buffer load a loop over the SIMD lanes. Kernels
// compiled without the switch read storage buffers.
#ifndef TEXEL_READS
#define TEXEL_READS 0
#endif

// A read-only input at binding B, read with READER(index): with TEXEL_READS a uniform
// texel buffer TEXELS of floats or uints, otherwise the storage buffer BLOCK { ARRAY[] }.
#if TEXEL_READS
#define FLOAT_INPUT(B, TEXELS, BLOCK, ARRAY, READER) \
  layout(binding = B) uniform samplerBuffer TEXELS; \
  float READER(uint i) { return texelFetch(TEXELS, int(i)).r; }
#define UINT_INPUT(B, TEXELS, BLOCK, ARRAY, READER) \
  layout(binding = B) uniform usamplerBuffer TEXELS; \
  uint READER(uint i) { return texelFetch(TEXELS, int(i)).r; }
#else
#define FLOAT_INPUT(B, TEXELS, BLOCK, ARRAY, READER) \
  layout(std430, binding = B) readonly buffer BLOCK { float ARRAY[]; }; \
  float READER(uint i) { return ARRAY[i]; }
#define UINT_INPUT(B, TEXELS, BLOCK, ARRAY, READER) \
  layout(std430, binding = B) readonly buffer BLOCK { uint ARRAY[]; }; \
  uint READER(uint i) { return ARRAY[i]; }
#endif

#endif
