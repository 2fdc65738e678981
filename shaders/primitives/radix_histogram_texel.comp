#version 450
// Radix sort histogram, texel reads (CPU drivers; gpu::RadixSorter picks it): radix_histogram.glsl.
#extension GL_GOOGLE_include_directive : require
#define RADIX_TEXELS
#include "radix_histogram.glsl"
