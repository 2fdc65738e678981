#include "scoring/cnn/network.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <set>

#include "engine/core/error.hpp"

namespace splatpose::scoring {
using nlohmann::json;

const char* to_string(OpType type) {
  switch (type) {
    case OpType::Conv2d: return "conv2d";
    case OpType::Depthwise: return "depthwise";
    case OpType::Pointwise: return "pointwise";
    case OpType::Activation: return "activation";
    case OpType::SqueezeExcite: return "squeeze_excite";
    case OpType::Add: return "add";
  }
  return "?";
}

const char* to_string(Activation activation) {
  switch (activation) {
    case Activation::None: return "none";
    case Activation::Relu6: return "relu6";
    case Activation::Swish: return "swish";
  }
  return "?";
}

int conv_output_size(int in, int kernel, int stride, int pad_before, int pad_after) {
  const int span = in + pad_before + pad_after - kernel;
  return span < 0 ? 0 : span / stride + 1;
}

std::array<int, 2> same_padding(int in, int kernel, int stride) {
  const int out = (in + stride - 1) / stride;
  const int total = std::max((out - 1) * stride + kernel - in, 0);
  return {total / 2, total - total / 2};
}

void fold_batch_norm(Layer& conv, const std::vector<float>& gamma, const std::vector<float>& beta,
                     const std::vector<float>& mean, const std::vector<float>& var, float eps) {
  if (conv.type != OpType::Conv2d && conv.type != OpType::Depthwise && conv.type != OpType::Pointwise)
    throw Error("layer '" + conv.name + "': batch norm can only fold into a convolution");
  const size_t n = static_cast<size_t>(conv.out_channels);
  if (gamma.size() != n || beta.size() != n || mean.size() != n || var.size() != n)
    throw Error("layer '" + conv.name + "': batch norm has " + std::to_string(gamma.size()) + " channels, conv has " +
                std::to_string(n));
  if (conv.bias.empty()) conv.bias.assign(n, 0.0f);
  const size_t per_out = conv.weights.size() / n;
  for (size_t o = 0; o < n; ++o) {
    // Double so the folded weights are the correctly rounded product.
    const double s = static_cast<double>(gamma[o]) / std::sqrt(static_cast<double>(var[o]) + eps);
    for (size_t i = 0; i < per_out; ++i) conv.weights[o * per_out + i] = static_cast<float>(conv.weights[o * per_out + i] * s);
    conv.bias[o] = static_cast<float>(beta[o] + (static_cast<double>(conv.bias[o]) - mean[o]) * s);
  }
}

// ---------------------------------------------------------------------------------------
// Shape bookkeeping and consistency checks.

static std::string where(const Network& net, size_t i) {
  return net.name + ": layer " + std::to_string(i) + " '" + net.layers[i].name + "' (" + to_string(net.layers[i].type) + ")";
}

void Network::validate() const {
  if (taps.empty()) throw Error(name + ": network has no taps");
  for (size_t i = 0; i < layers.size(); ++i) {
    const Layer& l = layers[i];
    const size_t want_inputs = l.type == OpType::Add ? 2 : 1;
    if (l.inputs.size() != want_inputs)
      throw Error(where(*this, i) + ": has " + std::to_string(l.inputs.size()) + " inputs, expected " +
                  std::to_string(want_inputs));
    for (int in : l.inputs) {
      if (in < kNetworkInput || in >= static_cast<int>(i)) throw Error(where(*this, i) + ": input index out of order");
      const int c = in == kNetworkInput ? input_channels : layers[in].out_channels;
      if (c != l.in_channels)
        throw Error(where(*this, i) + ": expects " + std::to_string(l.in_channels) + " input channels, gets " +
                    std::to_string(c));
    }
    if (l.kernel < 1 || l.stride < 1 || l.pad.top < 0 || l.pad.left < 0 || l.pad.bottom < 0 || l.pad.right < 0)
      throw Error(where(*this, i) + ": bad kernel/stride/padding");
    const size_t out = l.out_channels, in = l.in_channels, kk = static_cast<size_t>(l.kernel) * l.kernel;
    size_t want_weights = 0;
    switch (l.type) {
      case OpType::Conv2d: want_weights = out * in * kk; break;
      case OpType::Depthwise: want_weights = out * kk; break;
      case OpType::Pointwise:
        want_weights = out * in;
        if (l.kernel != 1 || l.stride != 1 || !(l.pad == Padding{}))
          throw Error(where(*this, i) + ": pointwise must be 1x1, stride 1, unpadded");
        break;
      case OpType::SqueezeExcite: {
        const size_t s = l.se_channels;
        if (s == 0 || l.se_reduce_w.size() != s * in || l.se_reduce_b.size() != s || l.se_expand_w.size() != in * s ||
            l.se_expand_b.size() != in)
          throw Error(where(*this, i) + ": squeeze-excitation weights do not match its channel counts");
        break;
      }
      case OpType::Activation:
      case OpType::Add: break;
    }
    const bool conv_like = l.type == OpType::Conv2d || l.type == OpType::Depthwise || l.type == OpType::Pointwise;
    if (!conv_like && out != in) throw Error(where(*this, i) + ": output channels must equal input channels");
    if (l.type == OpType::Depthwise && out != in) throw Error(where(*this, i) + ": depthwise needs in == out channels");
    if (conv_like && l.weights.size() != want_weights)
      throw Error(where(*this, i) + ": has " + std::to_string(l.weights.size()) + " weights, expected " +
                  std::to_string(want_weights));
    if (conv_like && !l.bias.empty() && l.bias.size() != out) throw Error(where(*this, i) + ": bias size mismatch");
  }
  for (const Tap& t : taps)
    if (t.layer < 0 || t.layer >= static_cast<int>(layers.size())) throw Error(name + ": tap '" + t.name + "' has no layer");
}

std::vector<Shape> Network::layer_shapes(int height, int width) const {
  std::vector<Shape> shapes(layers.size());
  const Shape input_shape{input_channels, height, width};
  for (size_t i = 0; i < layers.size(); ++i) {
    const Layer& l = layers[i];
    const Shape& in = l.inputs.empty() ? input_shape : (l.inputs[0] == kNetworkInput ? input_shape : shapes[l.inputs[0]]);
    Shape s{l.out_channels, in.height, in.width};
    if (l.type == OpType::Conv2d || l.type == OpType::Depthwise) {
      s.height = conv_output_size(in.height, l.kernel, l.stride, l.pad.top, l.pad.bottom);
      s.width = conv_output_size(in.width, l.kernel, l.stride, l.pad.left, l.pad.right);
    }
    if (l.type == OpType::Add) {
      const Shape& b = l.inputs[1] == kNetworkInput ? input_shape : shapes[l.inputs[1]];
      if (!(b == in)) throw Error(where(*this, i) + ": adds tensors of different shapes");
    }
    if (s.height <= 0 || s.width <= 0)
      throw Error(where(*this, i) + ": input " + std::to_string(height) + "x" + std::to_string(width) + " is too small");
    shapes[i] = s;
  }
  return shapes;
}

std::vector<Shape> Network::tap_shapes(int height, int width) const {
  const auto all = layer_shapes(height, width);
  std::vector<Shape> out;
  for (const Tap& t : taps) out.push_back(all.at(t.layer));
  return out;
}

int Network::find_layer(const std::string& layer_name) const {
  for (size_t i = 0; i < layers.size(); ++i)
    if (layers[i].name == layer_name) return static_cast<int>(i);
  return -1;
}

std::int64_t Network::macs(int height, int width) const {
  const auto shapes = layer_shapes(height, width);
  std::int64_t total = 0;
  for (size_t i = 0; i < layers.size(); ++i) {
    const Layer& l = layers[i];
    const std::int64_t hw = static_cast<std::int64_t>(shapes[i].height) * shapes[i].width;
    const std::int64_t kk = static_cast<std::int64_t>(l.kernel) * l.kernel;
    switch (l.type) {
      case OpType::Conv2d: total += hw * l.out_channels * l.in_channels * kk; break;
      case OpType::Depthwise: total += hw * l.out_channels * kk; break;
      case OpType::Pointwise: total += hw * l.out_channels * l.in_channels; break;
      case OpType::SqueezeExcite: total += hw * l.in_channels + 2LL * l.in_channels * l.se_channels; break;
      default: break;
    }
  }
  return total;
}

void prune_to_taps(Network& net) {
  std::vector<bool> needed(net.layers.size(), false);
  for (const Tap& t : net.taps) needed[t.layer] = true;
  for (int i = static_cast<int>(net.layers.size()) - 1; i >= 0; --i)
    if (needed[i])
      for (int in : net.layers[i].inputs)
        if (in != kNetworkInput) needed[in] = true;
  std::vector<int> remap(net.layers.size(), -2);
  std::vector<Layer> kept;
  for (size_t i = 0; i < net.layers.size(); ++i) {
    if (!needed[i]) continue;
    remap[i] = static_cast<int>(kept.size());
    kept.push_back(std::move(net.layers[i]));
    for (int& in : kept.back().inputs)
      if (in != kNetworkInput) in = remap[in];
  }
  for (Tap& t : net.taps) t.layer = remap[t.layer];
  net.layers = std::move(kept);
}

}  // namespace splatpose::scoring
