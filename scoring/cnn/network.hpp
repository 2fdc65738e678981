#pragma once
// A CNN described by data: an ordered layer list whose layers name their inputs by index,
// with batch norm already folded into the convolution weights and activations fused into
// the layer that produces them. The plain C++ forward (reference_cnn.hpp) and the device
// kernels both execute this same description.
#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "scoring/cnn/safetensors.hpp"

namespace splatpose::scoring {

enum class OpType {
  Conv2d,         // dense KxK convolution, OIHW weights [out][in][kh][kw], bias [out]
  Depthwise,      // one KxK filter per channel, weights [c][kh][kw], bias [c]
  Pointwise,      // 1x1 convolution, stride 1, no padding: weights [out][in], bias [out]
  Activation,     // elementwise `activation` on its one input
  SqueezeExcite,  // x * sigmoid(W2 act(W1 mean_hw(x) + b1) + b2), act = `activation`
  Add,            // elementwise sum of its two inputs (residual)
};

enum class Activation { None, Relu6, Swish };

// Zero padding added around the input before a convolution. Keras ZeroPadding2D + "valid"
// and TF/EfficientNet static "same" padding both become an explicit (possibly asymmetric)
// padding, so the kernels never need to know where it came from.
struct Padding {
  int top = 0, left = 0, bottom = 0, right = 0;
  bool operator==(const Padding&) const = default;
};

struct Layer {
  std::string name;
  OpType type = OpType::Conv2d;
  std::vector<int> inputs;  // indices of earlier layers; kNetworkInput = the input image
  int in_channels = 0;
  int out_channels = 0;
  int kernel = 1;  // square kernels only (all the backbones here use them)
  int stride = 1;
  Padding pad;
  Activation activation = Activation::None;  // applied after bias (for SE: the inner one)
  std::vector<float> weights;
  std::vector<float> bias;
  // SqueezeExcite only: reduce [se_channels][in], bias [se_channels]; expand [in][se_channels], bias [in].
  int se_channels = 0;
  std::vector<float> se_reduce_w, se_reduce_b, se_expand_w, se_expand_b;
};

inline constexpr int kNetworkInput = -1;

// How an RGB image in [0, 1] becomes the network input: resized to size x size, then
// (x - mean[c]) / std[c] per channel.
struct InputSpec {
  int size = 224;
  std::array<float, 3> mean{0.485f, 0.456f, 0.406f};  // ImageNet
  std::array<float, 3> std{0.229f, 0.224f, 0.225f};
};

// Keras MobileNetV2 expects x / 127.5 - 1 on 0..255, i.e. (x - 0.5) / 0.5 on [0, 1].
inline InputSpec keras_minus1_1_input() { return {224, {0.5f, 0.5f, 0.5f}, {0.5f, 0.5f, 0.5f}}; }
// ImageNet mean/std at `size`: the anomaly map's RGB term, whatever the backbone expects.
inline InputSpec imagenet_input(int size = 224) { return InputSpec{size}; }

struct Tap {
  std::string name;  // what `splatpose features` calls it
  int layer = 0;     // index of the layer whose output it is
};

struct Shape {
  int channels = 0, height = 0, width = 0;
  bool operator==(const Shape&) const = default;
};

struct Network {
  std::string name;
  InputSpec input;
  int input_channels = 3;
  std::vector<Layer> layers;  // topologically ordered; nothing after the last tap
  std::vector<Tap> taps;      // in increasing stride

  // Throws Error if a layer's inputs, channel counts or weight sizes are inconsistent.
  void validate() const;
  // Output shape of every layer for an input of height x width.
  std::vector<Shape> layer_shapes(int height, int width) const;
  std::vector<Shape> tap_shapes(int height, int width) const;
  int find_layer(const std::string& layer_name) const;  // -1 if absent
  // Multiply-accumulates of a forward at height x width (for GFLOP/s reports).
  std::int64_t macs(int height, int width) const;
};

// Output size of a convolution along one axis.
int conv_output_size(int in, int kernel, int stride, int pad_before, int pad_after);

// TF "same" padding of one axis for an input of `in` pixels: total = max((ceil(in/s)-1)*s + k - in, 0),
// split with the extra pixel after. Returns {before, after}.
std::array<int, 2> same_padding(int in, int kernel, int stride);

// Folds inference batch norm y = gamma (x - mean) / sqrt(var + eps) + beta into the
// weights and bias of a Conv2d / Depthwise / Pointwise layer (bias created if empty).
void fold_batch_norm(Layer& conv, const std::vector<float>& gamma, const std::vector<float>& beta,
                     const std::vector<float>& mean, const std::vector<float>& var, float eps = 1e-3f);

// Drops layers no tap depends on and renumbers the rest, so a network ends at its last
// tap: the builders' last step.
void prune_to_taps(Network& net);

// --- Keras MobileNetV2 (alpha 1.0) from ci/fetch-weights.sh's file ---
//
// Built from the Keras topology stored in the file's __metadata__ (keras_model_config),
// up to and including block_10. Taps (raw block outputs: after the projection BN and
// the residual add, before any activation, like the EfficientNet taps of the reference):
//   "expanded_conv_project_BN"  16 ch, stride 2  (112 px at 224)
//   "block_2_add"               24 ch, stride 4  ( 56 px)
//   "block_5_add"               32 ch, stride 8  ( 28 px)
//   "block_10_project_BN"       96 ch, stride 16 ( 14 px)
// Each is the last block of its resolution; at stride 16 the last block whose weights
// are still ImageNet (nsfwjs fine-tuned block_11 onwards).
Network mobilenet_v2_from_safetensors(const std::filesystem::path& path);
Network mobilenet_v2(const SafetensorsFile& weights);

// Generic: a Keras functional-model config (the JSON of model_config) plus its weights,
// cut after `last_layer`, taps named by Keras layer names. Supports InputLayer,
// ZeroPadding2D, Conv2D, DepthwiseConv2D (multiplier 1), BatchNormalization (folded into
// the conv before it), ReLU (max 6 or none) / Activation relu6, Add.
Network network_from_keras(const std::string& model_config_json, const SafetensorsFile& weights,
                           const std::string& last_layer, const std::vector<std::string>& tap_layers,
                           const InputSpec& input);

// --- EfficientNet-B4 as in efficientnet_pytorch (lukemelas), the reference backbone ---
//
// Names: _conv_stem.weight, _bn0.*, _blocks.<i>._expand_conv.weight, _blocks.<i>._bn0.*,
// _blocks.<i>._depthwise_conv.weight, _bn1.*, _se_reduce.{weight,bias},
// _se_expand.{weight,bias}, _project_conv.weight, _bn2.* (BN: weight, bias, running_mean,
// running_var; eps 1e-3). Static "same" padding computed for 380 px. Taps: outputs of
// blocks 1, 5, 9, 21 (24, 32, 56, 160 channels at strides 2, 4, 8, 16). ImageNet
// normalisation. Only the layers up to block 21 are built (and read). timm's names for
// the same tensors (conv_stem, bn1, blocks.<stage>.<index>.conv_dw / conv_pw / conv_pwl /
// se.conv_reduce ..., as in tf_efficientnet_b4) are accepted too; the architecture (static
// 380 px padding, eps 1e-3) stays the reference's either way.
Network efficientnet_b4_from_safetensors(const std::filesystem::path& path);
Network efficientnet_b4(const SafetensorsFile& weights);
// The timm name of an efficientnet_pytorch tensor name ("_blocks.3._bn1.weight" ->
// "blocks.1.1.bn2.weight").
std::string efficientnet_b4_timm_name(const std::string& name);
// A file of that layout with random (but well-scaled) weights, for tests and benchmarks.
SafetensorsFile efficientnet_b4_random_weights(std::uint32_t seed = 1);

const char* to_string(OpType type);
const char* to_string(Activation activation);

}  // namespace splatpose::scoring
