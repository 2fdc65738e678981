#version 450
// Depthwise 3x3 (depthwise.glsl).
const uint K = 3;
#extension GL_GOOGLE_include_directive : require
#include "depthwise.glsl"
