#version 450
// Adam, vec4 texel reads (CPU drivers; train::Adam picks it): adam.glsl.
#extension GL_GOOGLE_include_directive : require
#define ADAM_TEXELS
#include "adam.glsl"
