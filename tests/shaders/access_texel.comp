#version 450
// Float texel buffer in, storage buffer out (access_common.glsl).
#extension GL_GOOGLE_include_directive : require
layout(binding = 0) uniform samplerBuffer x;
layout(std430, binding = 1) writeonly buffer Y { float y[]; };
#define T float
#define LOAD(j) texelFetch(x, int(j)).x
#define STORE(i, v) y[i] = v
#include "access_common.glsl"
