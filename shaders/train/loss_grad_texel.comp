#version 450
// loss_grad, texel reads (CPU drivers; train::ImageLoss picks it): loss_grad.glsl.
#extension GL_GOOGLE_include_directive : require
#define TEXEL_INPUTS
#include "loss_grad.glsl"
