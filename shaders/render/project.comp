#version 450
// project, storage-buffer reads (GPUs): project.glsl.
#extension GL_GOOGLE_include_directive : require
#include "project.glsl"
