#pragma once
// Plain C++ forward of a Network: the reference every device kernel is checked against.
// Straightforward loops with double accumulation; nothing clever, so it is easy to trust.
#include <vector>

#include "engine/dataset/image.hpp"
#include "scoring/cnn/network.hpp"
#include "scoring/cnn/tensor.hpp"

namespace splatpose::scoring {

// RGB image in [0, 1] (any size) -> network input: resized to spec.size x spec.size with
// resize_linear (scoring/resize.hpp: bilinear, antialiased when shrinking; the device
// scorer uses the same filter), then (x - mean) / std,
// as a 3 x size x size CHW tensor. Throws Error unless the image has 3 channels.
Tensor prepare_input(const Image& rgb, const InputSpec& spec);

float apply_activation(Activation activation, float x);

// One layer on its input tensor(s) (one, or two for Add), in the order of layer.inputs.
Tensor run_layer_reference(const Layer& layer, const std::vector<const Tensor*>& inputs);

struct ForwardResult {
  std::vector<Tensor> taps;    // in network.taps order
  std::vector<Tensor> layers;  // every layer output, only when asked for (per-layer checks)
};

// Runs the whole network on a prepared input.
ForwardResult forward_reference(const Network& net, const Tensor& input, bool keep_layers = false);

}  // namespace splatpose::scoring
