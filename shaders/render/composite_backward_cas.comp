#version 450
// composite backward, accumulating with a compare-and-swap loop (no float atomics needed),
// one pixel per invocation (GPUs).
#define FLOAT_ATOMICS 0
#define ROWS 1
#include "composite_backward.glsl"
