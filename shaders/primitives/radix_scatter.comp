#version 450
// Radix sort scatter, storage-buffer reads (GPUs): radix_scatter.glsl.
#extension GL_GOOGLE_include_directive : require
#include "radix_scatter.glsl"
