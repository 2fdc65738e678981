// EfficientNet-B4 in efficientnet_pytorch's layout (timm's names accepted too).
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
