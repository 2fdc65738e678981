#version 450
// project, texel reads (CPU drivers; render::Renderer picks it): project.glsl.
#extension GL_GOOGLE_include_directive : require
#define TEXEL_INPUTS
#include "project.glsl"
