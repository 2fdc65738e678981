#version 450
// ssim_blur, storage-buffer reads (GPUs): ssim_blur.glsl.
#extension GL_GOOGLE_include_directive : require
#include "ssim_blur.glsl"
