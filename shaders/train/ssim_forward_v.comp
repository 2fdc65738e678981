#version 450
// ssim_forward_v, storage-buffer reads (GPUs): ssim_forward_v.glsl.
#extension GL_GOOGLE_include_directive : require
#include "ssim_forward_v.glsl"
