#version 450
// composite backward, accumulating with a compare-and-swap loop (no float atomics
// needed), ROWS pixels per invocation (composite_backward.glsl).
#define FLOAT_ATOMICS 0
#include "composite_backward.glsl"
