#version 450
// vec4 storage buffer in, vec4 storage buffer out (access_common.glsl).
#extension GL_GOOGLE_include_directive : require
layout(std430, binding = 0) readonly buffer X { vec4 x[]; };
layout(std430, binding = 1) writeonly buffer Y { vec4 y[]; };
#define T vec4
#define LOAD(j) x[j]
#define STORE(i, v) y[i] = v
#include "access_common.glsl"
