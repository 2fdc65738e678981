#version 450
// Radix sort histogram, storage-buffer reads (GPUs): radix_histogram.glsl.
#extension GL_GOOGLE_include_directive : require
#include "radix_histogram.glsl"
