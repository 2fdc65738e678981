#version 450
// Radix sort scatter, texel reads (CPU drivers; gpu::RadixSorter picks it): radix_scatter.glsl.
#extension GL_GOOGLE_include_directive : require
#define TEXEL_INPUTS
#include "radix_scatter.glsl"
