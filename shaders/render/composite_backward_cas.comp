#version 450
// composite backward, accumulating with a compare-and-swap loop (no float atomics needed).
#define FLOAT_ATOMICS 0
#include "composite_backward.glsl"
