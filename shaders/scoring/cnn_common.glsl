// Shared by the scoring shaders. Feature maps are [C][B][H][W] floats: channel-major with
// the batch inside the channel, so a 1x1 convolution over a batch is one matrix product
// whose columns are the B*H*W pixels, and every spatial kernel sees plain planes.
#ifndef SPLATPOSE_CNN_COMMON_GLSL
#define SPLATPOSE_CNN_COMMON_GLSL

// scoring::Activation: 0 none, 1 ReLU6, 2 swish (x * sigmoid(x)).
float activate(float x, uint act) {
  if (act == 1u) return min(max(x, 0.0), 6.0);
  if (act == 2u) return x / (1.0 + exp(-x));
  return x;
}

#endif
