#version 450
// composite backward, float atomic add, a column of 8 pixels per invocation (CPU drivers).
#extension GL_EXT_shader_atomic_float : require
#define FLOAT_ATOMICS 1
#define ROWS 8
#include "composite_backward.glsl"
