// Networks from a Keras (TF.js layers) topology: the generic builder and MobileNetV2.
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

}  // namespace splatpose::scoring
