#version 450
// vec4 texel buffer in, vec4 image buffer out (access_common.glsl).
#extension GL_GOOGLE_include_directive : require
layout(binding = 0) uniform samplerBuffer x;
layout(binding = 1, rgba32f) writeonly uniform imageBuffer y;
#define T vec4
#define LOAD(j) texelFetch(x, int(j))
#define STORE(i, v) imageStore(y, int(i), v)
#include "access_common.glsl"
