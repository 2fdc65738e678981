#version 450
// composite backward, accumulating with a compare-and-swap loop (no float atomics
// needed), ROWS pixels per invocation; each Gaussian's terms summed over the subgroup
// first (REDUCE) (composite_backward.glsl).
#define FLOAT_ATOMICS 0
#define REDUCE 1
#include "composite_backward.glsl"
