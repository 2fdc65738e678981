#version 450
// composite backward, accumulating with float atomic add (VK_EXT_shader_atomic_float),
// one pixel per invocation (GPUs).
#extension GL_EXT_shader_atomic_float : require
#define FLOAT_ATOMICS 1
#define ROWS 1
#include "composite_backward.glsl"
