#version 450
// ssim_blur, texel reads (CPU drivers; train::ImageLoss picks it): ssim_blur.glsl.
#extension GL_GOOGLE_include_directive : require
#define TEXEL_INPUTS
#include "ssim_blur.glsl"
