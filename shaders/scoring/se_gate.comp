#version 450
// Squeeze-excitation, step 2, one workgroup per image: squeezed = act(W1 mean + b1),
// gate = sigmoid(W2 squeezed + b2). Weights packed [W1 se x c][b1 se][W2 c x se][b2 c].
#extension GL_GOOGLE_include_directive : require
#include "common.glsl"
#include "cnn_common.glsl"

layout(constant_id = 0) const uint WG = 64;
layout(constant_id = 1) const uint MAX_SE = 256;
layout(local_size_x_id = 0) in;

layout(std430, binding = 0) readonly buffer Means { float means[]; };  // [c][batch]
layout(std430, binding = 1) readonly buffer Weights { float w[]; };
layout(std430, binding = 2) writeonly buffer Gates { float gates[]; };  // [c][batch]
layout(push_constant) uniform Push {
  uint channels, se, batch, act;
};

shared float squeezed[MAX_SE];

void main() {
  const uint b = gl_WorkGroupID.x;
  const uint t = gl_LocalInvocationID.x;
  const uint c_n = channels;
  const uint w1 = 0u, b1 = se * c_n, w2 = b1 + se, b2 = w2 + c_n * se;
  for (uint s = t; s < se; s += WG) {
    float acc = w[b1 + s];
    for (uint c = 0; c < c_n; ++c) acc += w[w1 + s * c_n + c] * means[c * batch + b];
    squeezed[s] = activate(acc, act);
  }
  barrier();
  for (uint c = t; c < c_n; c += WG) {
    float acc = w[b2 + c];
    for (uint s = 0; s < se; ++s) acc += w[w2 + c * se + s] * squeezed[s];
    gates[c * batch + b] = 1.0 / (1.0 + exp(-acc));
  }
}
