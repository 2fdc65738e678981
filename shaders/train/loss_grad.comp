#version 450
// loss_grad, storage-buffer reads (GPUs): loss_grad.glsl.
#extension GL_GOOGLE_include_directive : require
#include "loss_grad.glsl"
