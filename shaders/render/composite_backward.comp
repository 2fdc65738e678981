#version 450
// composite backward, accumulating with float atomic add (VK_EXT_shader_atomic_float),
// ROWS pixels per invocation (composite_backward.glsl).
#extension GL_EXT_shader_atomic_float : require
#define FLOAT_ATOMICS 1
#include "composite_backward.glsl"
