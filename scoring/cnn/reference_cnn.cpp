#include "scoring/cnn/reference_cnn.hpp"

#include <cmath>
#include <string>

#include "engine/core/error.hpp"
#include "scoring/cnn/resize.hpp"

namespace splatpose::scoring {

Tensor prepare_input(const Image& rgb, const InputSpec& spec) {
  if (rgb.channels != 3) throw Error("scoring input must be RGB, got " + std::to_string(rgb.channels) + " channels");
  if (rgb.empty()) throw Error("scoring input image is empty");
  Tensor t(3, spec.size, spec.size);
  std::vector<float> plane(static_cast<size_t>(rgb.width) * rgb.height);
  for (int c = 0; c < 3; ++c) {
    for (size_t p = 0; p < plane.size(); ++p) plane[p] = rgb.pixels[p * 3 + c];
    const auto r = resize_linear(plane, rgb.height, rgb.width, spec.size, spec.size);
    for (size_t p = 0; p < r.size(); ++p) t.plane(c)[p] = (r[p] - spec.mean[c]) / spec.std[c];
  }
  return t;
}

float apply_activation(Activation activation, float x) {
  switch (activation) {
    case Activation::None: return x;
    case Activation::Relu6: return std::fmin(std::fmax(x, 0.0f), 6.0f);
    case Activation::Swish: return static_cast<float>(x / (1.0 + std::exp(-static_cast<double>(x))));
  }
  return x;
}

namespace {

// Dense and depthwise convolution share the padded sliding window; `depthwise` picks
// whether output channel o reads all input channels or only channel o.
Tensor conv_reference(const Layer& l, const Tensor& in, bool depthwise) {
  const int oh = conv_output_size(in.height, l.kernel, l.stride, l.pad.top, l.pad.bottom);
  const int ow = conv_output_size(in.width, l.kernel, l.stride, l.pad.left, l.pad.right);
  Tensor out(l.out_channels, oh, ow);
  const int k = l.kernel;
  for (int o = 0; o < l.out_channels; ++o) {
    const int c_begin = depthwise ? o : 0, c_end = depthwise ? o + 1 : l.in_channels;
    for (int y = 0; y < oh; ++y)
      for (int x = 0; x < ow; ++x) {
        double acc = l.bias.empty() ? 0.0 : l.bias[o];
        for (int c = c_begin; c < c_end; ++c) {
          const float* w = l.weights.data() + (static_cast<size_t>(o) * (depthwise ? 1 : l.in_channels) + (c - c_begin)) * k * k;
          for (int ky = 0; ky < k; ++ky) {
            const int iy = y * l.stride + ky - l.pad.top;
            if (iy < 0 || iy >= in.height) continue;  // zero padding
            for (int kx = 0; kx < k; ++kx) {
              const int ix = x * l.stride + kx - l.pad.left;
              if (ix < 0 || ix >= in.width) continue;
              acc += static_cast<double>(w[ky * k + kx]) * in.at(c, iy, ix);
            }
          }
        }
        out.at(o, y, x) = apply_activation(l.activation, static_cast<float>(acc));
      }
  }
  return out;
}

// 1x1: a [out x in] by [in x HW] matrix product, accumulated a plane at a time in double.
Tensor pointwise_reference(const Layer& l, const Tensor& in) {
  Tensor out(l.out_channels, in.height, in.width);
  const size_t hw = in.plane_size();
  std::vector<double> acc(hw);
  for (int o = 0; o < l.out_channels; ++o) {
    std::fill(acc.begin(), acc.end(), l.bias.empty() ? 0.0 : l.bias[o]);
    for (int c = 0; c < l.in_channels; ++c) {
      const double w = l.weights[static_cast<size_t>(o) * l.in_channels + c];
      const float* src = in.plane(c);
      for (size_t p = 0; p < hw; ++p) acc[p] += w * src[p];
    }
    float* dst = out.plane(o);
    for (size_t p = 0; p < hw; ++p) dst[p] = apply_activation(l.activation, static_cast<float>(acc[p]));
  }
  return out;
}

Tensor squeeze_excite_reference(const Layer& l, const Tensor& in) {
  const int c_n = l.in_channels, s_n = l.se_channels;
  const size_t hw = in.plane_size();
  std::vector<double> mean(c_n);
  for (int c = 0; c < c_n; ++c) {
    double s = 0.0;
    for (size_t p = 0; p < hw; ++p) s += in.plane(c)[p];
    mean[c] = s / static_cast<double>(hw);
  }
  std::vector<double> squeezed(s_n);
  for (int s = 0; s < s_n; ++s) {
    double acc = l.se_reduce_b[s];
    for (int c = 0; c < c_n; ++c) acc += static_cast<double>(l.se_reduce_w[static_cast<size_t>(s) * c_n + c]) * mean[c];
    squeezed[s] = apply_activation(l.activation, static_cast<float>(acc));
  }
  Tensor out(c_n, in.height, in.width);
  for (int c = 0; c < c_n; ++c) {
    double acc = l.se_expand_b[c];
    for (int s = 0; s < s_n; ++s) acc += static_cast<double>(l.se_expand_w[static_cast<size_t>(c) * s_n + s]) * squeezed[s];
    const double gate = 1.0 / (1.0 + std::exp(-acc));
    for (size_t p = 0; p < hw; ++p) out.plane(c)[p] = static_cast<float>(in.plane(c)[p] * gate);
  }
  return out;
}

}  // namespace

Tensor run_layer_reference(const Layer& l, const std::vector<const Tensor*>& inputs) {
  const size_t want = l.type == OpType::Add ? 2 : 1;
  if (inputs.size() != want || !inputs[0] || (want == 2 && !inputs[1]))
    throw Error("layer '" + l.name + "': wrong number of inputs");
  const Tensor& in = *inputs[0];
  if (in.channels != l.in_channels)
    throw Error("layer '" + l.name + "': input has " + std::to_string(in.channels) + " channels, expects " +
                std::to_string(l.in_channels));
  switch (l.type) {
    case OpType::Conv2d: return conv_reference(l, in, false);
    case OpType::Depthwise: return conv_reference(l, in, true);
    case OpType::Pointwise: return pointwise_reference(l, in);
    case OpType::SqueezeExcite: return squeeze_excite_reference(l, in);
    case OpType::Activation: {
      Tensor out = in;
      for (float& v : out.data) v = apply_activation(l.activation, v);
      return out;
    }
    case OpType::Add: {
      const Tensor& b = *inputs[1];
      if (!in.same_shape(b)) throw Error("layer '" + l.name + "': adds tensors of different shapes");
      Tensor out = in;
      for (size_t i = 0; i < out.data.size(); ++i) out.data[i] = apply_activation(l.activation, out.data[i] + b.data[i]);
      return out;
    }
  }
  throw Error("layer '" + l.name + "': unknown op");
}

ForwardResult forward_reference(const Network& net, const Tensor& input, bool keep_layers) {
  if (input.channels != net.input_channels)
    throw Error(net.name + ": input has " + std::to_string(input.channels) + " channels, expects " +
                std::to_string(net.input_channels));
  // Free each output after its last reader so a 224 px forward stays small.
  std::vector<int> last_use(net.layers.size(), -1);
  for (size_t i = 0; i < net.layers.size(); ++i)
    for (int in : net.layers[i].inputs)
      if (in != kNetworkInput) last_use[in] = static_cast<int>(i);
  std::vector<bool> is_tap(net.layers.size(), false);
  for (const Tap& t : net.taps) is_tap[t.layer] = true;

  std::vector<Tensor> outputs(net.layers.size());
  ForwardResult result;
  for (size_t i = 0; i < net.layers.size(); ++i) {
    const Layer& l = net.layers[i];
    std::vector<const Tensor*> ins;
    for (int in : l.inputs) ins.push_back(in == kNetworkInput ? &input : &outputs[in]);
    outputs[i] = run_layer_reference(l, ins);
    for (int in : l.inputs)
      if (in != kNetworkInput && last_use[in] == static_cast<int>(i) && !is_tap[in] && !keep_layers)
        outputs[in] = Tensor();
  }
  for (const Tap& t : net.taps) result.taps.push_back(outputs[t.layer]);
  if (keep_layers) result.layers = std::move(outputs);
  return result;
}

}  // namespace splatpose::scoring
