#version 450
// Depthwise 5x5 (depthwise.glsl).
const uint K = 5;
#extension GL_GOOGLE_include_directive : require
#include "depthwise.glsl"
