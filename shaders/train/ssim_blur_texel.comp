#version 450
// ssim_blur, texel reads (CPU drivers; train::ImageLoss picks it): ssim_blur.glsl.
#extension GL_GOOGLE_include_directive : require
#define LOSS_TEXELS
#include "ssim_blur.glsl"
