#version 450
// ssim_forward_h, texel reads (CPU drivers; train::ImageLoss picks it): ssim_forward_h.glsl.
#extension GL_GOOGLE_include_directive : require
#define TEXEL_INPUTS
#include "ssim_forward_h.glsl"
