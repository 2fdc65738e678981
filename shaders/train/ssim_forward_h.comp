#version 450
// ssim_forward_h, storage-buffer reads (GPUs): ssim_forward_h.glsl.
#extension GL_GOOGLE_include_directive : require
#include "ssim_forward_h.glsl"
