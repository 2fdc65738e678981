#version 450
// vec4 image buffer in, vec4 image buffer out (access_common.glsl).
#extension GL_GOOGLE_include_directive : require
layout(binding = 0, rgba32f) readonly uniform imageBuffer x;
layout(binding = 1, rgba32f) writeonly uniform imageBuffer y;
#define T vec4
#define LOAD(j) imageLoad(x, int(j))
#define STORE(i, v) imageStore(y, int(i), v)
#include "access_common.glsl"
