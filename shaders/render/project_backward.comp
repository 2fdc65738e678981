#version 450
// project_backward, storage-buffer reads (GPUs): project_backward.glsl.
#extension GL_GOOGLE_include_directive : require
#include "project_backward.glsl"
