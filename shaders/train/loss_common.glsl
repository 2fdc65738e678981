// Shared by the image-loss passes (train/loss.cpp): planar float images, the separable
// 11-tap Gaussian window and the push block every loss pass takes.
#ifndef SPLATPOSE_LOSS_COMMON_GLSL
#define SPLATPOSE_LOSS_COMMON_GLSL
#extension GL_EXT_control_flow_attributes : require
#include "common.glsl"  // FLOAT_INPUT for the passes' inputs

// One invocation per RUN outputs; WG invocations per workgroup (train/loss.cpp: kWG).
layout(constant_id = 0) const uint WG = 256;
layout(local_size_x_id = 0) in;

const uint TAPS = 11, HALF = 5;
// Each invocation of a blur pass computes RUN consecutive outputs along the blur direction
// from RUN + TAPS - 1 loaded inputs (instead of TAPS loads per output): on CPU drivers the
// loads are the cost. A specialisation constant: train/loss.cpp sets it (kRun) and sizes
// the dispatches with it.
layout(constant_id = 1) const uint RUN = 8;
const uint SPAN = RUN + TAPS - 1;

layout(push_constant) uniform Push {
  float weights[TAPS];  // normalised 1-D Gaussian, sigma 1.5 (computed on the host)
  uint width;
  uint height;
  uint planes;       // ssim_blur: planes of width*height floats
  float scale_ssim;  // -lambda / N: d loss / d mean(SSIM map), N = 3 W H
  float scale_l1;    // (1 - lambda) / N
};

// SSIM stabilisers for images in [0, 1] (3DGS: (0.01)^2 and (0.03)^2).
const float C1 = 0.0001;
const float C2 = 0.0009;

#endif
