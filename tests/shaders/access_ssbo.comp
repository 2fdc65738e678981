#version 450
// Storage buffer in, storage buffer out (access_common.glsl).
#extension GL_GOOGLE_include_directive : require
layout(std430, binding = 0) readonly buffer X { float x[]; };
layout(std430, binding = 1) writeonly buffer Y { float y[]; };
#define T float
#define LOAD(j) x[j]
#define STORE(i, v) y[i] = v
#include "access_common.glsl"
