#version 450
// composite backward, compare-and-swap, a column of 8 pixels per invocation (CPU drivers).
#define FLOAT_ATOMICS 0
#define ROWS 8
#include "composite_backward.glsl"
