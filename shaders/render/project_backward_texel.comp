#version 450
// project_backward, texel reads (CPU drivers; render::Renderer::record_backward picks
// it): project_backward.glsl.
#extension GL_GOOGLE_include_directive : require
#define TEXEL_INPUTS
#include "project_backward.glsl"
