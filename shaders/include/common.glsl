// Shared helpers for every compute shader.
#ifndef SPLATPOSE_COMMON_GLSL
#define SPLATPOSE_COMMON_GLSL

// Linear workgroup index of a dispatch split over x and y by groups_1d() (engine/commands.hpp).
uint linear_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }

#endif
