#version 450
// Adam, vec4 storage-buffer reads (GPUs): adam.glsl.
#extension GL_GOOGLE_include_directive : require
#include "adam.glsl"
