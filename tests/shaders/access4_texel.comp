#version 450
// vec4 texel buffer in, vec4 storage buffer out (access_common.glsl).
#extension GL_GOOGLE_include_directive : require
layout(binding = 0) uniform samplerBuffer x;
layout(std430, binding = 1) writeonly buffer Y { vec4 y[]; };
#define T vec4
#define LOAD(j) texelFetch(x, int(j))
#define STORE(i, v) y[i] = v
#include "access_common.glsl"
