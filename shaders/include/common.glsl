// Shared helpers for every compute shader.
#ifndef SPLATPOSE_COMMON_GLSL
#define SPLATPOSE_COMMON_GLSL

// Linear workgroup index of a dispatch split over x and y by groups_1d() (engine/commands.hpp).
uint linear_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }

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

#endif
