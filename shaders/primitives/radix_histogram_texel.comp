#version 450
// Radix sort histogram, texel reads (CPU drivers; gpu::RadixSorter picks it): radix_histogram.glsl.
#extension GL_GOOGLE_include_directive : require
#define TEXEL_INPUTS
#include "radix_histogram.glsl"
