#version 450
// Float texel buffer in, float image buffer out (access_common.glsl).
#extension GL_GOOGLE_include_directive : require
layout(binding = 0) uniform samplerBuffer x;
layout(binding = 1, r32f) writeonly uniform imageBuffer y;
#define T float
#define LOAD(j) texelFetch(x, int(j)).x
#define STORE(i, v) imageStore(y, int(i), vec4(v))
#include "access_common.glsl"
