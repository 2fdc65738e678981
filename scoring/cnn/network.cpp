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

// Drops layers no tap depends on and renumbers the rest, so a network ends at its last tap.
static void prune_to_taps(Network& net) {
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

// ---------------------------------------------------------------------------------------
// Keras (TF.js layers) topology.

namespace {

struct KerasValue {
  int layer = kNetworkInput;  // producing network layer
  Padding pad;                // pending ZeroPadding2D, consumed by the next convolution
  bool padded = false;
  int height = 0, width = 0;  // spatial size at the nominal input size (for "same")
  int channels = 0;
};

std::vector<float> values_of(const SafetensorsFile& w, const std::string& name, const std::vector<std::int64_t>& shape) {
  return w.get(name, shape).values;
}

// Keras [kh][kw][in][out] -> [out][in][kh][kw].
std::vector<float> keras_conv_to_oihw(const std::vector<float>& k, int kh, int kw, int in, int out) {
  std::vector<float> w(k.size());
  for (int y = 0; y < kh; ++y)
    for (int x = 0; x < kw; ++x)
      for (int i = 0; i < in; ++i)
        for (int o = 0; o < out; ++o)
          w[((static_cast<size_t>(o) * in + i) * kh + y) * kw + x] = k[((static_cast<size_t>(y) * kw + x) * in + i) * out + o];
  return w;
}

std::array<int, 2> pair_of(const json& v, const std::string& what) {
  if (v.is_number_integer()) return {v.get<int>(), v.get<int>()};
  if (v.is_array() && v.size() == 2 && v[0].is_number_integer()) return {v[0].get<int>(), v[1].get<int>()};
  throw Error("keras layer: bad " + what);
}

}  // namespace

static Network keras_network(const std::string& model_config_json, const SafetensorsFile& weights,
                             const std::string& last_layer, const std::vector<std::string>& tap_layers,
                             const InputSpec& input, const std::string& src) {
  json cfg;
  try {
    cfg = json::parse(model_config_json);
  } catch (const json::exception& e) {
    throw Error(src + ": keras_model_config is not valid JSON (" + e.what() + ")");
  }
  const json* layers_json = nullptr;
  if (cfg.contains("config") && cfg["config"].contains("layers")) layers_json = &cfg["config"]["layers"];
  else if (cfg.contains("layers")) layers_json = &cfg["layers"];
  if (!layers_json || !layers_json->is_array()) throw Error(src + ": keras_model_config has no layer list");

  // Who reads each Keras output: fusing BN/ReLU into a conv is only valid when the
  // intermediate value has no other reader and is not a tap.
  std::map<std::string, int> readers;
  auto inbound_names = [](const json& layer) {
    std::vector<std::string> names;
    if (!layer.contains("inbound_nodes")) return names;
    for (const auto& node : layer["inbound_nodes"])
      for (const auto& in : node) names.push_back(in.at(0).get<std::string>());
    return names;
  };
  for (const auto& layer : *layers_json)
    for (const auto& n : inbound_names(layer)) ++readers[n];
  const std::set<std::string> taps_set(tap_layers.begin(), tap_layers.end());

  Network net;
  net.name = cfg.value("config", json::object()).value("name", std::string("keras"));
  net.input = input;
  std::map<std::string, KerasValue> values;
  bool reached_last = false;

  for (const auto& lj : *layers_json) {
    const std::string cls = lj.at("class_name").get<std::string>();
    const json& c = lj.at("config");
    const std::string name = lj.contains("name") ? lj["name"].get<std::string>() : c.at("name").get<std::string>();
    const std::string here = src + ": keras layer '" + name + "' (" + cls + ")";
    const auto in_names = inbound_names(lj);
    std::vector<KerasValue> ins;
    for (const auto& n : in_names) {
      auto it = values.find(n);
      if (it == values.end()) throw Error(here + ": input '" + n + "' is not built (unsupported layer before it?)");
      ins.push_back(it->second);
    }
    auto one_input = [&]() -> const KerasValue& {
      if (ins.size() != 1) throw Error(here + ": expected one input");
      return ins[0];
    };
    auto unpadded = [&](const KerasValue& v) {
      if (v.padded) throw Error(here + ": ZeroPadding2D output must feed a convolution");
    };
    auto fusable = [&](const KerasValue& v, const std::string& value_name) {
      if (v.padded || v.layer == kNetworkInput) return false;
      const Layer& p = net.layers[v.layer];
      return readers[value_name] == 1 && !taps_set.count(value_name) && p.activation == Activation::None &&
             (p.type == OpType::Conv2d || p.type == OpType::Depthwise || p.type == OpType::Pointwise);
    };

    KerasValue out;
    if (cls == "InputLayer") {
      const auto& shape = c.at("batch_input_shape");
      out.layer = kNetworkInput;
      out.height = shape.size() == 4 && shape[1].is_number() ? shape[1].get<int>() : input.size;
      out.width = shape.size() == 4 && shape[2].is_number() ? shape[2].get<int>() : input.size;
      out.channels = shape.size() == 4 && shape[3].is_number() ? shape[3].get<int>() : 3;
      if (c.value("data_format", "channels_last") != "channels_last") throw Error(here + ": only channels_last");
      net.input_channels = out.channels;
    } else if (cls == "ZeroPadding2D") {
      out = one_input();
      unpadded(out);
      const json& p = c.at("padding");
      std::array<int, 2> tb, lr;
      if (p.is_number_integer()) tb = lr = {p.get<int>(), p.get<int>()};
      else if (p.is_array() && p.size() == 2) {
        tb = pair_of(p[0], "padding");
        lr = pair_of(p[1], "padding");
      } else throw Error(here + ": bad padding");
      if (std::min({tb[0], tb[1], lr[0], lr[1]}) < 0) throw Error(here + ": negative padding");
      out.pad = {tb[0], lr[0], tb[1], lr[1]};
      out.padded = true;
      out.height += tb[0] + tb[1];
      out.width += lr[0] + lr[1];
    } else if (cls == "Conv2D" || cls == "DepthwiseConv2D") {
      const KerasValue& in = one_input();
      const bool depthwise = cls == "DepthwiseConv2D";
      const auto k = pair_of(c.at("kernel_size"), "kernel_size");
      const auto s = pair_of(c.at("strides"), "strides");
      if (k[0] != k[1] || s[0] != s[1]) throw Error(here + ": only square kernels and strides");
      if (k[0] < 1 || s[0] < 1) throw Error(here + ": kernel and stride must be positive");
      if (c.contains("dilation_rate") && pair_of(c["dilation_rate"], "dilation_rate") != std::array<int, 2>{1, 1})
        throw Error(here + ": dilation is not supported");
      if (c.value("activation", "linear") != "linear") throw Error(here + ": fused activation is not supported");
      if (depthwise && c.value("depth_multiplier", 1) != 1) throw Error(here + ": depth_multiplier must be 1");
      Layer l;
      l.name = name;
      l.inputs = {in.layer};
      l.in_channels = in.channels;
      l.out_channels = depthwise ? in.channels : c.at("filters").get<int>();
      l.kernel = k[0];
      l.stride = s[0];
      l.pad = in.pad;
      const std::string padding = c.value("padding", "valid");
      if (padding == "same") {
        if (in.padded) throw Error(here + ": ZeroPadding2D before a 'same' convolution");
        const auto ph = same_padding(in.height, l.kernel, l.stride), pw = same_padding(in.width, l.kernel, l.stride);
        l.pad = {ph[0], pw[0], ph[1], pw[1]};
      } else if (padding != "valid") {
        throw Error(here + ": padding '" + padding + "' is not supported");
      }
      if (depthwise) {
        l.type = OpType::Depthwise;
        // [kh][kw][c][1] -> [c][kh][kw]
        const auto kw = values_of(weights, name + "/depthwise_kernel", {l.kernel, l.kernel, l.in_channels, 1});
        l.weights.resize(kw.size());
        const int kk = l.kernel * l.kernel;
        for (int p = 0; p < kk; ++p)
          for (int ch = 0; ch < l.in_channels; ++ch) l.weights[static_cast<size_t>(ch) * kk + p] = kw[static_cast<size_t>(p) * l.in_channels + ch];
      } else {
        const auto kw = values_of(weights, name + "/kernel", {l.kernel, l.kernel, l.in_channels, l.out_channels});
        l.weights = keras_conv_to_oihw(kw, l.kernel, l.kernel, l.in_channels, l.out_channels);
        l.type = l.kernel == 1 && l.stride == 1 && l.pad == Padding{} ? OpType::Pointwise : OpType::Conv2d;
      }
      if (c.value("use_bias", false)) l.bias = values_of(weights, name + "/bias", {l.out_channels});
      out.layer = static_cast<int>(net.layers.size());
      out.channels = l.out_channels;
      out.height = conv_output_size(in.height, l.kernel, l.stride, l.pad.top, l.pad.bottom);
      out.width = conv_output_size(in.width, l.kernel, l.stride, l.pad.left, l.pad.right);
      net.layers.push_back(std::move(l));
    } else if (cls == "BatchNormalization") {
      const KerasValue& in = one_input();
      if (!fusable(in, in_names[0])) throw Error(here + ": batch norm must directly follow a convolution it alone reads");
      const auto axis = c.value("axis", -1);
      if (axis != -1 && axis != 3) throw Error(here + ": batch norm must be over channels");
      Layer& conv = net.layers[in.layer];
      const std::vector<std::int64_t> shape{conv.out_channels};
      const auto n = static_cast<size_t>(conv.out_channels);
      const auto gamma = c.value("scale", true) ? values_of(weights, name + "/gamma", shape) : std::vector<float>(n, 1.0f);
      const auto beta = c.value("center", true) ? values_of(weights, name + "/beta", shape) : std::vector<float>(n, 0.0f);
      fold_batch_norm(conv, gamma, beta, values_of(weights, name + "/moving_mean", shape),
                      values_of(weights, name + "/moving_variance", shape), c.value("epsilon", 1e-3f));
      out = in;
    } else if (cls == "ReLU" || cls == "Activation") {
      const KerasValue& in = one_input();
      unpadded(in);
      Activation act;
      if (cls == "ReLU") {
        const bool relu6 = c.contains("max_value") && c["max_value"].is_number() && c["max_value"].get<double>() == 6.0;
        if (!relu6 || c.value("negative_slope", 0.0) != 0.0 || c.value("threshold", 0.0) != 0.0)
          throw Error(here + ": only ReLU(max_value=6) is supported");
        act = Activation::Relu6;
      } else {
        const std::string a = c.value("activation", "");
        if (a == "linear") {
          values[name] = in;
          continue;
        }
        if (a == "relu6") act = Activation::Relu6;
        else if (a == "swish" || a == "silu") act = Activation::Swish;
        else throw Error(here + ": activation '" + a + "' is not supported");
      }
      out = in;
      if (fusable(in, in_names[0])) {
        net.layers[in.layer].activation = act;
      } else {
        Layer l;
        l.name = name;
        l.type = OpType::Activation;
        l.activation = act;
        l.inputs = {in.layer};
        l.in_channels = l.out_channels = in.channels;
        out.layer = static_cast<int>(net.layers.size());
        net.layers.push_back(std::move(l));
      }
    } else if (cls == "Add") {
      if (ins.size() != 2) throw Error(here + ": only two-input Add is supported");
      unpadded(ins[0]);
      unpadded(ins[1]);
      if (ins[0].channels != ins[1].channels || ins[0].height != ins[1].height || ins[0].width != ins[1].width)
        throw Error(here + ": inputs differ in shape");
      Layer l;
      l.name = name;
      l.type = OpType::Add;
      l.inputs = {ins[0].layer, ins[1].layer};
      l.in_channels = l.out_channels = ins[0].channels;
      out = ins[0];
      out.layer = static_cast<int>(net.layers.size());
      net.layers.push_back(std::move(l));
    } else {
      throw Error(here + ": layer type is not supported");
    }
    values[name] = out;
    if (name == last_layer) {
      reached_last = true;
      break;
    }
  }
  if (!reached_last) throw Error(src + ": keras model has no layer '" + last_layer + "'");
  for (const auto& t : tap_layers) {
    auto it = values.find(t);
    if (it == values.end()) throw Error(src + ": tap layer '" + t + "' is not in the model up to '" + last_layer + "'");
    if (it->second.layer == kNetworkInput || it->second.padded) throw Error(src + ": tap '" + t + "' is not a layer output");
    net.taps.push_back({t, it->second.layer});
  }
  prune_to_taps(net);
  net.validate();
  return net;
}

Network network_from_keras(const std::string& model_config_json, const SafetensorsFile& weights,
                           const std::string& last_layer, const std::vector<std::string>& tap_layers,
                           const InputSpec& input) {
  const std::string src = weights.source.empty() ? "keras model" : weights.source;
  try {
    return keras_network(model_config_json, weights, last_layer, tap_layers, input, src);
  } catch (const json::exception& e) {
    // A field of the wrong JSON type somewhere in the config: still one line naming the file.
    throw Error(src + ": keras_model_config is malformed (" + e.what() + ")");
  }
}

Network mobilenet_v2(const SafetensorsFile& weights) {
  auto it = weights.metadata.find("keras_model_config");
  if (it == weights.metadata.end())
    throw Error((weights.source.empty() ? "weights" : weights.source) +
                ": no keras_model_config in __metadata__ (not converted by assets/convert/tfjs_to_safetensors.js?)");
  Network net = network_from_keras(
      it->second, weights, "block_10_project_BN",
      {"expanded_conv_project_BN", "block_2_add", "block_5_add", "block_10_project_BN"}, keras_minus1_1_input());
  net.name = "mobilenet_v2";
  return net;
}

Network mobilenet_v2_from_safetensors(const std::filesystem::path& path) { return mobilenet_v2(read_safetensors(path)); }

// ---------------------------------------------------------------------------------------
// EfficientNet-B4 (efficientnet_pytorch layout).

namespace {

struct BlockSpec {
  int kernel, stride, expand, in, out;
  int se;      // squeezed channels: max(1, int(block input * 0.25))
  int size380; // input size of the block in the 380 px network, for static same padding
};

constexpr int kB4Stem = 48;
constexpr int kB4LastBlock = 21;  // last tap; later blocks are not built
const int kB4Taps[] = {1, 5, 9, 21};

// B0 stage table scaled by width 1.4 / depth 1.8 (round_filters / round_repeats of
// efficientnet_pytorch): repeats 2,4,4,6,6,8,2 and widths 24,32,56,112,160,272,448.
std::vector<BlockSpec> b4_blocks() {
  struct Stage {
    int repeats, kernel, stride, expand, out;
  };
  const Stage stages[] = {{2, 3, 1, 1, 24}, {4, 3, 2, 6, 32}, {4, 5, 2, 6, 56},  {6, 3, 2, 6, 112},
                          {6, 5, 1, 6, 160}, {8, 5, 2, 6, 272}, {2, 3, 1, 6, 448}};
  std::vector<BlockSpec> blocks;
  int channels = kB4Stem, size = (380 + 1) / 2;
  for (const Stage& s : stages)
    for (int r = 0; r < s.repeats; ++r) {
      const int stride = r == 0 ? s.stride : 1;
      blocks.push_back({s.kernel, stride, s.expand, channels, s.out, std::max(1, channels / 4), size});
      channels = s.out;
      size = (size + stride - 1) / stride;
    }
  return blocks;
}

Padding static_same(int size380, int kernel, int stride) {
  const auto p = same_padding(size380, kernel, stride);
  return {p[0], p[0], p[1], p[1]};
}

std::vector<std::int64_t> oihw(int o, int i, int k) { return {o, i, k, k}; }

void fold_torch_bn(Layer& conv, const SafetensorsFile& w, const std::string& prefix) {
  const std::vector<std::int64_t> shape{conv.out_channels};
  fold_batch_norm(conv, w.get(prefix + ".weight", shape).values, w.get(prefix + ".bias", shape).values,
                  w.get(prefix + ".running_mean", shape).values, w.get(prefix + ".running_var", shape).values, 1e-3f);
}

// Shapes of every tensor the B4 builder reads, in build order; BN prefixes map to 4 tensors.
struct TensorNeed {
  std::string name;
  std::vector<std::int64_t> shape;
  enum Kind { Conv, BnGamma, BnBeta, BnMean, BnVar, Bias } kind;
  int fan_in;
};

std::vector<TensorNeed> b4_tensors() {
  std::vector<TensorNeed> t;
  auto bn = [&](const std::string& p, int c) {
    t.push_back({p + ".weight", {c}, TensorNeed::BnGamma, 0});
    t.push_back({p + ".bias", {c}, TensorNeed::BnBeta, 0});
    t.push_back({p + ".running_mean", {c}, TensorNeed::BnMean, 0});
    t.push_back({p + ".running_var", {c}, TensorNeed::BnVar, 0});
  };
  t.push_back({"_conv_stem.weight", oihw(kB4Stem, 3, 3), TensorNeed::Conv, 27});
  bn("_bn0", kB4Stem);
  const auto blocks = b4_blocks();
  for (int b = 0; b <= kB4LastBlock; ++b) {
    const BlockSpec& s = blocks[b];
    const std::string p = "_blocks." + std::to_string(b);
    const int mid = s.in * s.expand;
    if (s.expand != 1) {
      t.push_back({p + "._expand_conv.weight", oihw(mid, s.in, 1), TensorNeed::Conv, s.in});
      bn(p + "._bn0", mid);
    }
    t.push_back({p + "._depthwise_conv.weight", oihw(mid, 1, s.kernel), TensorNeed::Conv, s.kernel * s.kernel});
    bn(p + "._bn1", mid);
    t.push_back({p + "._se_reduce.weight", oihw(s.se, mid, 1), TensorNeed::Conv, mid});
    t.push_back({p + "._se_reduce.bias", {s.se}, TensorNeed::Bias, 0});
    t.push_back({p + "._se_expand.weight", oihw(mid, s.se, 1), TensorNeed::Conv, s.se});
    t.push_back({p + "._se_expand.bias", {mid}, TensorNeed::Bias, 0});
    t.push_back({p + "._project_conv.weight", oihw(s.out, mid, 1), TensorNeed::Conv, mid});
    bn(p + "._bn2", s.out);
  }
  return t;
}

// timm names the same tensors by stage and index within the stage, with the BN/conv
// numbering depending on whether the block expands. Returns the timm name of an
// efficientnet_pytorch name.
std::string timm_name_of(const std::string& name) {
  const auto dot = name.rfind('.');
  const std::string module = name.substr(0, dot), param = name.substr(dot);
  if (module == "_conv_stem") return "conv_stem" + param;
  if (module == "_bn0") return "bn1" + param;
  // "_blocks.<b>.<part>"
  const auto second = module.find('.', 8);
  const int b = std::stoi(module.substr(8, second - 8));
  const std::string part = module.substr(second + 1);
  const auto blocks = b4_blocks();
  int stage = 0, index = b;
  const int repeats[] = {2, 4, 4, 6, 6, 8, 2};
  while (index >= repeats[stage]) index -= repeats[stage++];
  const bool expands = blocks[b].expand != 1;
  const std::map<std::string, std::string> expanding = {
      {"_expand_conv", "conv_pw"},       {"_bn0", "bn1"},          {"_depthwise_conv", "conv_dw"},
      {"_bn1", "bn2"},                   {"_se_reduce", "se.conv_reduce"}, {"_se_expand", "se.conv_expand"},
      {"_project_conv", "conv_pwl"},     {"_bn2", "bn3"}};
  const std::map<std::string, std::string> separable = {
      {"_depthwise_conv", "conv_dw"}, {"_bn1", "bn1"},           {"_se_reduce", "se.conv_reduce"},
      {"_se_expand", "se.conv_expand"}, {"_project_conv", "conv_pw"}, {"_bn2", "bn2"}};
  const auto& table = expands ? expanding : separable;
  return "blocks." + std::to_string(stage) + "." + std::to_string(index) + "." + table.at(part) + param;
}

// A timm state dict renamed to the efficientnet_pytorch names the builder reads.
SafetensorsFile from_timm_names(const SafetensorsFile& w) {
  SafetensorsFile out;
  out.source = w.source;
  out.metadata = w.metadata;
  for (const auto& need : b4_tensors()) out.tensors[need.name] = w.get(timm_name_of(need.name));
  return out;
}

}  // namespace

Network efficientnet_b4(const SafetensorsFile& weights) {
  if (!weights.contains("_conv_stem.weight")) {
    if (!weights.contains("conv_stem.weight"))
      throw Error((weights.source.empty() ? "weights" : weights.source) +
                  ": not an EfficientNet state dict (neither '_conv_stem.weight' nor timm's 'conv_stem.weight')");
    return efficientnet_b4(from_timm_names(weights));
  }
  const SafetensorsFile& w = weights;
  Network net;
  net.name = "efficientnet_b4";
  net.input = InputSpec{};  // ImageNet mean/std at 224
  auto add = [&](Layer l) {
    net.layers.push_back(std::move(l));
    return static_cast<int>(net.layers.size()) - 1;
  };
  Layer stem;
  stem.name = "_conv_stem";
  stem.type = OpType::Conv2d;
  stem.inputs = {kNetworkInput};
  stem.in_channels = 3;
  stem.out_channels = kB4Stem;
  stem.kernel = 3;
  stem.stride = 2;
  stem.pad = static_same(380, 3, 2);
  stem.activation = Activation::Swish;
  stem.weights = w.get("_conv_stem.weight", oihw(kB4Stem, 3, 3)).values;
  fold_torch_bn(stem, w, "_bn0");
  int x = add(std::move(stem));

  const auto blocks = b4_blocks();
  for (int b = 0; b <= kB4LastBlock; ++b) {
    const BlockSpec& s = blocks[b];
    const std::string p = "_blocks." + std::to_string(b);
    const int block_input = x;
    const int mid = s.in * s.expand;
    if (s.expand != 1) {
      Layer e;
      e.name = p + "._expand_conv";
      e.type = OpType::Pointwise;
      e.inputs = {x};
      e.in_channels = s.in;
      e.out_channels = mid;
      e.activation = Activation::Swish;
      e.weights = w.get(e.name + ".weight", oihw(mid, s.in, 1)).values;
      fold_torch_bn(e, w, p + "._bn0");
      x = add(std::move(e));
    }
    Layer d;
    d.name = p + "._depthwise_conv";
    d.type = OpType::Depthwise;
    d.inputs = {x};
    d.in_channels = d.out_channels = mid;
    d.kernel = s.kernel;
    d.stride = s.stride;
    d.pad = static_same(s.size380, s.kernel, s.stride);
    d.activation = Activation::Swish;
    d.weights = w.get(d.name + ".weight", oihw(mid, 1, s.kernel)).values;
    fold_torch_bn(d, w, p + "._bn1");
    x = add(std::move(d));

    Layer se;
    se.name = p + "._se";
    se.type = OpType::SqueezeExcite;
    se.inputs = {x};
    se.in_channels = se.out_channels = mid;
    se.se_channels = s.se;
    se.activation = Activation::Swish;
    se.se_reduce_w = w.get(p + "._se_reduce.weight", oihw(s.se, mid, 1)).values;
    se.se_reduce_b = w.get(p + "._se_reduce.bias", {s.se}).values;
    se.se_expand_w = w.get(p + "._se_expand.weight", oihw(mid, s.se, 1)).values;
    se.se_expand_b = w.get(p + "._se_expand.bias", {mid}).values;
    x = add(std::move(se));

    Layer pr;
    pr.name = p + "._project_conv";
    pr.type = OpType::Pointwise;
    pr.inputs = {x};
    pr.in_channels = mid;
    pr.out_channels = s.out;
    pr.weights = w.get(pr.name + ".weight", oihw(s.out, mid, 1)).values;
    fold_torch_bn(pr, w, p + "._bn2");
    x = add(std::move(pr));

    if (s.stride == 1 && s.in == s.out) {  // id_skip (drop connect is training-only)
      Layer r;
      r.name = p + "._add";
      r.type = OpType::Add;
      r.inputs = {block_input, x};
      r.in_channels = r.out_channels = s.out;
      x = add(std::move(r));
    }
    if (std::find(std::begin(kB4Taps), std::end(kB4Taps), b) != std::end(kB4Taps))
      net.taps.push_back({"block_" + std::to_string(b), x});
  }
  net.validate();
  return net;
}

std::string efficientnet_b4_timm_name(const std::string& name) { return timm_name_of(name); }

Network efficientnet_b4_from_safetensors(const std::filesystem::path& path) { return efficientnet_b4(read_safetensors(path)); }

SafetensorsFile efficientnet_b4_random_weights(std::uint32_t seed) {
  // Own uniform from raw mt19937 output: std:: distributions differ between libraries,
  // and tests want the same weights everywhere.
  std::mt19937 gen(seed);
  auto uniform = [&](float lo, float hi) { return lo + (hi - lo) * static_cast<float>((gen() >> 8) * (1.0 / 16777216.0)); };
  SafetensorsFile file;
  for (const auto& need : b4_tensors()) {
    NamedTensor t;
    t.shape = need.shape;
    t.values.resize(static_cast<size_t>(t.numel()));
    for (float& v : t.values) {
      switch (need.kind) {
        case TensorNeed::Conv: {
          const float a = std::sqrt(6.0f / static_cast<float>(need.fan_in));  // He-uniform keeps activations O(1)
          v = uniform(-a, a);
          break;
        }
        case TensorNeed::BnGamma: v = uniform(0.5f, 1.5f); break;
        case TensorNeed::BnBeta: v = uniform(-0.2f, 0.2f); break;
        case TensorNeed::BnMean: v = uniform(-0.2f, 0.2f); break;
        case TensorNeed::BnVar: v = uniform(0.5f, 2.0f); break;
        case TensorNeed::Bias: v = uniform(-0.2f, 0.2f); break;
      }
    }
    file.tensors.emplace(need.name, std::move(t));
  }
  file.metadata["format"] = "efficientnet_pytorch";
  file.metadata["note"] = "random weights (efficientnet_b4_random_weights)";
  return file;
}

}  // namespace splatpose::scoring
