// The backbones as built from data: Keras MobileNetV2 from the converted nsfwjs weights
// (cross-checked against an independent NHWC implementation written from the Keras
// definition), EfficientNet-B4 with random weights, and the Keras topology reader on a
// hand-written model.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "engine/core/error.hpp"
#include "scoring/anomaly_map.hpp"
#include "scoring/cnn/network.hpp"
#include "scoring/cnn/reference_cnn.hpp"
#include "scoring/cnn/safetensors.hpp"
#include "testkit/testkit.hpp"

namespace fs = std::filesystem;
using namespace splatpose;
using namespace splatpose::scoring;

namespace {

const fs::path kMobileNetWeights = fs::path(SPLATPOSE_SOURCE_DIR) / "assets/weights/mobilenet_v2.safetensors";

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

double relative_l2(const std::vector<float>& got, const std::vector<float>& want) {
  double num = 0, den = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    num += (static_cast<double>(got[i]) - want[i]) * (static_cast<double>(got[i]) - want[i]);
    den += static_cast<double>(want[i]) * want[i];
  }
  return std::sqrt(num / den);
}

// A deterministic test picture with edges, gradients and texture, not 224 px (so the
// resize runs).
Image test_picture(int w, int h) {
  Image img(w, h, 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const float u = static_cast<float>(x) / w, v = static_cast<float>(y) / h;
      const bool disc = (u - 0.4f) * (u - 0.4f) + (v - 0.5f) * (v - 0.5f) < 0.05f;
      img.at(x, y, 0) = disc ? 0.9f : 0.2f + 0.6f * u;
      img.at(x, y, 1) = 0.5f + 0.4f * std::sin(20.0f * u) * std::cos(13.0f * v);
      img.at(x, y, 2) = (x / 16 + y / 16) % 2 ? 0.8f : 0.1f;
    }
  return img;
}

// --- An independent MobileNetV2 in Keras' own terms: NHWC, Keras kernel layouts, batch
// norm applied (not folded), float accumulation, block table from the paper. It shares
// nothing with scoring/network.cpp but the weight file.
struct Hwc {
  int h = 0, w = 0, c = 0;
  std::vector<float> d;
  Hwc(int h_, int w_, int c_) : h(h_), w(w_), c(c_), d(static_cast<size_t>(h_) * w_ * c_, 0.0f) {}
  float& at(int y, int x, int ch) { return d[(static_cast<size_t>(y) * w + x) * c + ch]; }
  float at(int y, int x, int ch) const { return d[(static_cast<size_t>(y) * w + x) * c + ch]; }
};

// Keras conv: kernel [kh][kw][in][out] (or depthwise [kh][kw][c][1]); pad_before/after per axis.
Hwc keras_conv(const Hwc& in, const NamedTensor& k, int stride, int pad_before, int pad_after, bool depthwise) {
  const int kh = static_cast<int>(k.shape[0]), kw = static_cast<int>(k.shape[1]);
  const int co = depthwise ? in.c : static_cast<int>(k.shape[3]);
  const int oh = (in.h + pad_before + pad_after - kh) / stride + 1, ow = (in.w + pad_before + pad_after - kw) / stride + 1;
  Hwc out(oh, ow, co);
  for (int y = 0; y < oh; ++y)
    for (int x = 0; x < ow; ++x)
      for (int ky = 0; ky < kh; ++ky) {
        const int iy = y * stride + ky - pad_before;
        if (iy < 0 || iy >= in.h) continue;
        for (int kx = 0; kx < kw; ++kx) {
          const int ix = x * stride + kx - pad_before;
          if (ix < 0 || ix >= in.w) continue;
          const float* src = &in.d[(static_cast<size_t>(iy) * in.w + ix) * in.c];
          float* dst = &out.d[(static_cast<size_t>(y) * ow + x) * co];
          const float* kp = &k.values[(static_cast<size_t>(ky) * kw + kx) * in.c * (depthwise ? 1 : co)];
          if (depthwise) {
            for (int ch = 0; ch < in.c; ++ch) dst[ch] += src[ch] * kp[ch];
          } else {
            for (int ci = 0; ci < in.c; ++ci)
              for (int o = 0; o < co; ++o) dst[o] += src[ci] * kp[static_cast<size_t>(ci) * co + o];
          }
        }
      }
  return out;
}

void keras_bn(Hwc& t, const SafetensorsFile& w, const std::string& name) {
  const auto &g = w.get(name + "/gamma").values, &b = w.get(name + "/beta").values;
  const auto &m = w.get(name + "/moving_mean").values, &v = w.get(name + "/moving_variance").values;
  for (size_t i = 0; i < t.d.size(); ++i) {
    const size_t ch = i % t.c;
    t.d[i] = g[ch] * (t.d[i] - m[ch]) / std::sqrt(v[ch] + 1e-3f) + b[ch];
  }
}

void relu6(Hwc& t) {
  for (float& v : t.d) v = std::min(std::max(v, 0.0f), 6.0f);
}

std::vector<float> to_chw(const Hwc& t) {
  std::vector<float> out(t.d.size());
  for (int y = 0; y < t.h; ++y)
    for (int x = 0; x < t.w; ++x)
      for (int ch = 0; ch < t.c; ++ch) out[(static_cast<size_t>(ch) * t.h + y) * t.w + x] = t.at(y, x, ch);
  return out;
}

std::vector<Hwc> independent_mobilenet_v2(const SafetensorsFile& w, const Tensor& chw) {
  Hwc x(chw.height, chw.width, 3);
  for (int y = 0; y < x.h; ++y)
    for (int xx = 0; xx < x.w; ++xx)
      for (int ch = 0; ch < 3; ++ch) x.at(y, xx, ch) = chw.at(ch, y, xx);
  std::vector<Hwc> taps;
  // Stride-2 convs: ZeroPadding2D((0,1),(0,1)) then valid; stride 1: same = 1 each side.
  x = keras_conv(x, w.get("Conv1/kernel"), 2, 0, 1, false);
  keras_bn(x, w, "bn_Conv1");
  relu6(x);
  x = keras_conv(x, w.get("expanded_conv_depthwise/depthwise_kernel"), 1, 1, 1, true);
  keras_bn(x, w, "expanded_conv_depthwise_BN");
  relu6(x);
  x = keras_conv(x, w.get("expanded_conv_project/kernel"), 1, 0, 0, false);
  keras_bn(x, w, "expanded_conv_project_BN");
  taps.push_back(x);
  struct Block {
    int out, stride;
  };
  const Block blocks[] = {{24, 2}, {24, 1}, {32, 2}, {32, 1}, {32, 1}, {64, 2}, {64, 1}, {64, 1}, {64, 1}, {96, 1}};
  for (int i = 1; i <= 10; ++i) {
    const Block& b = blocks[i - 1];
    const std::string p = "block_" + std::to_string(i) + "_";
    Hwc e = keras_conv(x, w.get(p + "expand/kernel"), 1, 0, 0, false);
    keras_bn(e, w, p + "expand_BN");
    relu6(e);
    e = keras_conv(e, w.get(p + "depthwise/depthwise_kernel"), b.stride, b.stride == 2 ? 0 : 1, 1, true);
    keras_bn(e, w, p + "depthwise_BN");
    relu6(e);
    e = keras_conv(e, w.get(p + "project/kernel"), 1, 0, 0, false);
    keras_bn(e, w, p + "project_BN");
    if (b.stride == 1 && x.c == b.out)
      for (size_t j = 0; j < e.d.size(); ++j) e.d[j] += x.d[j];
    x = std::move(e);
    if (i == 2 || i == 5 || i == 10) taps.push_back(x);
  }
  return taps;
}

}  // namespace

TEST(ScoringMobileNetV2, BuildsFromTopologyWithExpectedTaps) {
  if (!fs::exists(kMobileNetWeights))
    GTEST_SKIP() << kMobileNetWeights << " missing: run ci/fetch-weights.sh to fetch and convert nsfwjs@4.3.0";
  const Network net = mobilenet_v2_from_safetensors(kMobileNetWeights);
  EXPECT_EQ(net.name, "mobilenet_v2");
  // Conv1, expanded_conv dw + project, 10 blocks x (expand, dw, project), 6 residual adds.
  EXPECT_EQ(net.layers.size(), 1u + 2u + 30u + 6u);
  ASSERT_EQ(net.taps.size(), 4u);
  EXPECT_EQ(net.taps[0].name, "expanded_conv_project_BN");
  EXPECT_EQ(net.taps[1].name, "block_2_add");
  EXPECT_EQ(net.taps[2].name, "block_5_add");
  EXPECT_EQ(net.taps[3].name, "block_10_project_BN");
  EXPECT_EQ(net.layers.back().name, "block_10_project");  // nothing after the last tap
  EXPECT_EQ(net.tap_shapes(224, 224), (std::vector<Shape>{{16, 112, 112}, {24, 56, 56}, {32, 28, 28}, {96, 14, 14}}));
  EXPECT_EQ(net.input.mean[0], 0.5f);
  EXPECT_EQ(net.input.std[0], 0.5f);

  const Layer& conv1 = net.layers[0];
  EXPECT_EQ(conv1.type, OpType::Conv2d);
  EXPECT_EQ(conv1.stride, 2);
  EXPECT_EQ(conv1.pad, (Padding{0, 0, 1, 1}));  // ZeroPadding2D((0,1),(0,1))
  EXPECT_EQ(conv1.activation, Activation::Relu6);
  const Layer& dw1 = net.layers[net.find_layer("block_1_depthwise")];
  EXPECT_EQ(dw1.type, OpType::Depthwise);
  EXPECT_EQ(dw1.pad, (Padding{0, 0, 1, 1}));
  const Layer& dw2 = net.layers[net.find_layer("block_2_depthwise")];
  EXPECT_EQ(dw2.pad, (Padding{1, 1, 1, 1}));  // "same", stride 1
  const Layer& proj = net.layers[net.find_layer("block_2_project")];
  EXPECT_EQ(proj.type, OpType::Pointwise);
  EXPECT_EQ(proj.activation, Activation::None);
  std::cout << "mobilenet_v2 up to block_10: " << net.macs(224, 224) / 1e6 << " MMAC at 224\n";
}

TEST(ScoringMobileNetV2, ReferenceMatchesIndependentKerasImplementation) {
  if (!fs::exists(kMobileNetWeights))
    GTEST_SKIP() << kMobileNetWeights << " missing: run ci/fetch-weights.sh to fetch and convert nsfwjs@4.3.0";
  const SafetensorsFile weights = read_safetensors(kMobileNetWeights);
  const Network net = mobilenet_v2(weights);
  const Tensor input = prepare_input(test_picture(300, 260), net.input);

  auto t0 = std::chrono::steady_clock::now();
  const auto ours = forward_reference(net, input);
  const double t_ref = seconds_since(t0);
  t0 = std::chrono::steady_clock::now();
  const auto theirs = independent_mobilenet_v2(weights, input);
  const double t_ind = seconds_since(t0);
  std::cout << "reference forward (mobilenet_v2 to block_10, 224 px): " << t_ref * 1e3 << " ms; independent NHWC: "
            << t_ind * 1e3 << " ms\n";
  RecordProperty("reference_forward_ms", std::to_string(t_ref * 1e3));

  ASSERT_EQ(ours.taps.size(), theirs.size());
  for (size_t i = 0; i < theirs.size(); ++i) {
    const Tensor& t = ours.taps[i];
    ASSERT_EQ(t.channels, theirs[i].c);
    ASSERT_EQ(t.height, theirs[i].h);
    ASSERT_EQ(t.width, theirs[i].w);
    const double err = relative_l2(t.data, to_chw(theirs[i]));
    std::cout << net.taps[i].name << ": relative L2 " << err << "\n";
    EXPECT_LT(err, 1e-5) << net.taps[i].name;
    double sq = 0;
    for (float v : t.data) sq += static_cast<double>(v) * v;
    EXPECT_GT(std::sqrt(sq / static_cast<double>(t.data.size())), 0.05) << "tap " << i << " is all but zero";
  }
}

TEST(ScoringMobileNetV2, AnomalyMapOnRealWeights) {
  if (!fs::exists(kMobileNetWeights))
    GTEST_SKIP() << kMobileNetWeights << " missing: run ci/fetch-weights.sh to fetch and convert nsfwjs@4.3.0";
  const Network net = mobilenet_v2_from_safetensors(kMobileNetWeights);
  const Image render = test_picture(224, 224);
  const AnomalyMap same = anomaly_map_reference(net, render, render);
  EXPECT_EQ(same.score, 0.0f);
  Image query = render;
  for (int y = 150; y < 180; ++y)
    for (int x = 40; x < 70; ++x)
      for (int c = 0; c < 3; ++c) query.at(x, y, c) = c == 1 ? 1.0f : 0.0f;
  const auto t0 = std::chrono::steady_clock::now();
  const AnomalyMap m = anomaly_map_reference(net, query, render);
  std::cout << "reference anomaly map (2 forwards + map): " << seconds_since(t0) * 1e3 << " ms\n";
  const auto peak = std::max_element(m.values.begin(), m.values.end()) - m.values.begin();
  const int px = static_cast<int>(peak % 224), py = static_cast<int>(peak / 224);
  EXPECT_GE(px, 30);
  EXPECT_LT(px, 80);
  EXPECT_GE(py, 140);
  EXPECT_LT(py, 190);
  EXPECT_LT(m.at(200, 20), 0.1f * m.score);
}

TEST(ScoringMobileNetV2, MissingFileAndMetadataAreReported) {
  EXPECT_THROW(mobilenet_v2_from_safetensors("/nonexistent/mobilenet_v2.safetensors"), Error);
  SafetensorsFile f;
  f.source = "x.safetensors";
  try {
    mobilenet_v2(f);
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("keras_model_config"), std::string::npos) << e.what();
  }
}

TEST(ScoringKeras, TopologyReaderFoldsPadsAndFuses) {
  // input 4x4x1 -> pad((0,1),(0,1)) -> conv 3x3 s2 (2 filters) -> BN -> ReLU6 -> dw 3x3 same
  // -> BN -> conv 1x1 same -> BN -> add(relu, bn)
  const std::string cfg = R"({"class_name":"Model","config":{"name":"mini","layers":[
    {"class_name":"InputLayer","name":"in","config":{"name":"in","batch_input_shape":[null,4,4,1]},"inbound_nodes":[]},
    {"class_name":"ZeroPadding2D","name":"pad","config":{"name":"pad","padding":[[0,1],[0,1]]},"inbound_nodes":[[["in",0,0,{}]]]},
    {"class_name":"Conv2D","name":"c","config":{"name":"c","filters":2,"kernel_size":[3,3],"strides":[2,2],"padding":"valid","use_bias":false,"activation":"linear"},"inbound_nodes":[[["pad",0,0,{}]]]},
    {"class_name":"BatchNormalization","name":"c_bn","config":{"name":"c_bn","epsilon":0.001},"inbound_nodes":[[["c",0,0,{}]]]},
    {"class_name":"ReLU","name":"c_relu","config":{"name":"c_relu","max_value":6},"inbound_nodes":[[["c_bn",0,0,{}]]]},
    {"class_name":"DepthwiseConv2D","name":"d","config":{"name":"d","kernel_size":[3,3],"strides":[1,1],"padding":"same","use_bias":false,"depth_multiplier":1},"inbound_nodes":[[["c_relu",0,0,{}]]]},
    {"class_name":"BatchNormalization","name":"d_bn","config":{"name":"d_bn"},"inbound_nodes":[[["d",0,0,{}]]]},
    {"class_name":"Conv2D","name":"p","config":{"name":"p","filters":2,"kernel_size":[1,1],"strides":[1,1],"padding":"same","use_bias":true},"inbound_nodes":[[["d_bn",0,0,{}]]]},
    {"class_name":"BatchNormalization","name":"p_bn","config":{"name":"p_bn"},"inbound_nodes":[[["p",0,0,{}]]]},
    {"class_name":"Add","name":"sum","config":{"name":"sum"},"inbound_nodes":[[["c_relu",0,0,{}],["p_bn",0,0,{}]]]},
    {"class_name":"Conv2D","name":"after","config":{"name":"after","filters":2,"kernel_size":[1,1],"strides":[1,1],"padding":"same"},"inbound_nodes":[[["sum",0,0,{}]]]}
  ]}})";
  SafetensorsFile w;
  auto put = [&](const std::string& n, std::vector<std::int64_t> shape, float fill) {
    NamedTensor t{shape, {}};
    t.values.assign(static_cast<size_t>(t.numel()), fill);
    w.tensors[n] = t;
  };
  put("c/kernel", {3, 3, 1, 2}, 0.0f);
  w.tensors["c/kernel"].values[(0 * 3 + 1) * 2 + 1] = 1.0f;  // (ky 0, kx 1, in 0, out 1)
  for (const char* bn : {"c_bn", "d_bn", "p_bn"}) {
    put(std::string(bn) + "/gamma", {2}, 2.0f);
    put(std::string(bn) + "/beta", {2}, 0.5f);
    put(std::string(bn) + "/moving_mean", {2}, 1.0f);
    put(std::string(bn) + "/moving_variance", {2}, 1.0f - 1e-3f);
  }
  put("d/depthwise_kernel", {3, 3, 2, 1}, 0.1f);
  put("p/kernel", {1, 1, 2, 2}, 0.25f);
  put("p/bias", {2}, 0.0f);
  put("after/kernel", {1, 1, 2, 2}, 1.0f);

  const Network net = network_from_keras(cfg, w, "after", {"sum"}, keras_minus1_1_input());
  ASSERT_EQ(net.layers.size(), 4u);  // "after" is pruned: no tap reads it
  EXPECT_EQ(net.layers[0].type, OpType::Conv2d);
  EXPECT_EQ(net.layers[0].pad, (Padding{0, 0, 1, 1}));
  EXPECT_EQ(net.layers[0].activation, Activation::Relu6);
  // Folded: w' = w * 2 / sqrt(1), b' = 0.5 - 1 * 2; OIHW index of (out 1, in 0, ky 0, kx 1).
  EXPECT_FLOAT_EQ(net.layers[0].weights[1 * 9 + 0 * 3 + 1], 2.0f);
  EXPECT_FLOAT_EQ(net.layers[0].bias[1], -1.5f);
  EXPECT_EQ(net.layers[1].type, OpType::Depthwise);
  EXPECT_EQ(net.layers[1].pad, (Padding{1, 1, 1, 1}));
  EXPECT_EQ(net.layers[2].type, OpType::Pointwise);
  EXPECT_EQ(net.layers[3].type, OpType::Add);
  EXPECT_EQ(net.layers[3].inputs, (std::vector<int>{0, 2}));
  EXPECT_EQ(net.tap_shapes(4, 4), (std::vector<Shape>{{2, 2, 2}}));

  // Channel 1 of the conv reads input (2y, 2x+1): relu6(2 * v - 1.5).
  Tensor in(1, 4, 4);
  for (int i = 0; i < 16; ++i) in.data[i] = 0.1f * static_cast<float>(i);
  const auto r = forward_reference(net, in, true);
  for (int y = 0; y < 2; ++y)
    for (int x = 0; x < 2; ++x)
      EXPECT_FLOAT_EQ(r.layers[0].at(1, y, x), std::clamp(2.0f * in.at(0, 2 * y, 2 * x + 1) - 1.5f, 0.0f, 6.0f));

  // A tap on the pre-BN conv output forbids folding the BN into it.
  EXPECT_THROW(network_from_keras(cfg, w, "sum", {"c"}, keras_minus1_1_input()), Error);
  EXPECT_THROW(network_from_keras(cfg, w, "nope", {"sum"}, keras_minus1_1_input()), Error);
  w.tensors.erase("p/bias");
  EXPECT_THROW(network_from_keras(cfg, w, "sum", {"sum"}, keras_minus1_1_input()), Error);
}

TEST(ScoringKeras, MalformedConfigIsAnError) {
  SafetensorsFile w;
  w.source = "m.safetensors";
  for (const char* cfg : {"not json", R"({"layers": 3})", R"({"layers":[{"class_name":"InputLayer","config":5}]})",
                          R"({"layers":[{"class_name":"InputLayer","name":"in","config":{"batch_input_shape":[null,4,4,1]},"inbound_nodes":[]},
                                        {"class_name":"ReLU","name":"r","config":{"max_value":6},"inbound_nodes":"x"}]})",
                          R"({"layers":[{"class_name":"InputLayer","name":"in","config":{"batch_input_shape":[null,4,4,1]},"inbound_nodes":[]},
                                        {"class_name":"Conv2D","name":"c","config":{"filters":1,"kernel_size":3,"strides":0},"inbound_nodes":[[["in",0,0,{}]]]}]})",
                          R"({"layers":[{"class_name":"Dense","name":"d","config":{},"inbound_nodes":[]}]})"}) {
    try {
      network_from_keras(cfg, w, "r", {"r"}, keras_minus1_1_input());
      ADD_FAILURE() << cfg;
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind("m.safetensors: ", 0), 0u) << e.what();
    }
  }
}

TEST(ScoringEfficientNetB4, RandomWeightsGiveReferenceTapShapes) {
  const SafetensorsFile w = efficientnet_b4_random_weights(11);
  const Network net = efficientnet_b4(w);
  ASSERT_EQ(net.taps.size(), 4u);
  EXPECT_EQ(net.taps[0].name, "block_1");
  EXPECT_EQ(net.taps[3].name, "block_21");
  EXPECT_EQ(net.tap_shapes(224, 224), (std::vector<Shape>{{24, 112, 112}, {32, 56, 56}, {56, 28, 28}, {160, 14, 14}}));
  // Static same padding from the 380 px network, applied as-is at 224.
  EXPECT_EQ(net.layers[0].pad, (Padding{0, 0, 1, 1}));
  EXPECT_EQ(net.layers[net.find_layer("_blocks.6._depthwise_conv")].pad, (Padding{2, 2, 2, 2}));
  EXPECT_EQ(net.layers[net.find_layer("_blocks.10._depthwise_conv")].pad, (Padding{0, 0, 1, 1}));
  EXPECT_EQ(net.layers[net.find_layer("_blocks.16._depthwise_conv")].pad, (Padding{2, 2, 2, 2}));
  EXPECT_EQ(net.layers[net.find_layer("_blocks.0._se")].se_channels, 12);
  EXPECT_EQ(net.layers[net.find_layer("_blocks.21._se")].se_channels, 40);
  EXPECT_EQ(net.find_layer("_blocks.0._add"), -1);  // 48 -> 24: no residual
  EXPECT_NE(net.find_layer("_blocks.1._add"), -1);
  EXPECT_EQ(net.input.mean[0], 0.485f);

  const Tensor input = prepare_input(test_picture(256, 256), net.input);
  const auto t0 = std::chrono::steady_clock::now();
  const auto r = forward_reference(net, input);
  std::cout << "reference forward (efficientnet_b4 to block 21, random weights, 224 px): " << seconds_since(t0) * 1e3
            << " ms, " << net.macs(224, 224) / 1e6 << " MMAC\n";
  for (size_t i = 0; i < r.taps.size(); ++i) {
    double sq = 0;
    for (float v : r.taps[i].data) {
      ASSERT_TRUE(std::isfinite(v)) << "tap " << i;
      sq += static_cast<double>(v) * v;
    }
    EXPECT_GT(sq, 0.0) << "tap " << i;
  }
}

TEST(ScoringEfficientNetB4, LoadsFromFileAndNamesMissingTensors) {
  const fs::path dir = testkit::temp_dir("efficientnet_b4");
  SafetensorsFile w = efficientnet_b4_random_weights(5);
  write_safetensors(dir / "b4.safetensors", w);
  const Network a = efficientnet_b4(w), b = efficientnet_b4_from_safetensors(dir / "b4.safetensors");
  ASSERT_EQ(a.layers.size(), b.layers.size());
  for (size_t i = 0; i < a.layers.size(); ++i) EXPECT_EQ(a.layers[i].weights, b.layers[i].weights) << a.layers[i].name;

  w.tensors.erase("_blocks.7._se_expand.bias");
  w.source = "b4.safetensors";
  try {
    efficientnet_b4(w);
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_STREQ(e.what(), "b4.safetensors: tensor '_blocks.7._se_expand.bias' missing");
  }
}

TEST(ScoringEfficientNetB4, AcceptsTimmNames) {
  EXPECT_EQ(efficientnet_b4_timm_name("_conv_stem.weight"), "conv_stem.weight");
  EXPECT_EQ(efficientnet_b4_timm_name("_bn0.running_var"), "bn1.running_var");
  EXPECT_EQ(efficientnet_b4_timm_name("_blocks.1._project_conv.weight"), "blocks.0.1.conv_pw.weight");
  EXPECT_EQ(efficientnet_b4_timm_name("_blocks.1._bn2.bias"), "blocks.0.1.bn2.bias");
  EXPECT_EQ(efficientnet_b4_timm_name("_blocks.3._bn1.weight"), "blocks.1.1.bn2.weight");
  EXPECT_EQ(efficientnet_b4_timm_name("_blocks.6._se_expand.bias"), "blocks.2.0.se.conv_expand.bias");
  EXPECT_EQ(efficientnet_b4_timm_name("_blocks.21._project_conv.weight"), "blocks.4.5.conv_pwl.weight");
  EXPECT_EQ(efficientnet_b4_timm_name("_blocks.21._bn2.running_mean"), "blocks.4.5.bn3.running_mean");

  const SafetensorsFile w = efficientnet_b4_random_weights(9);
  SafetensorsFile timm;
  for (const auto& [name, t] : w.tensors) timm.tensors[efficientnet_b4_timm_name(name)] = t;
  ASSERT_EQ(timm.tensors.size(), w.tensors.size());  // the renaming is one-to-one
  const Network a = efficientnet_b4(w), b = efficientnet_b4(timm);
  ASSERT_EQ(a.layers.size(), b.layers.size());
  for (size_t i = 0; i < a.layers.size(); ++i) {
    EXPECT_EQ(a.layers[i].weights, b.layers[i].weights) << a.layers[i].name;
    EXPECT_EQ(a.layers[i].bias, b.layers[i].bias) << a.layers[i].name;
    EXPECT_EQ(a.layers[i].se_expand_b, b.layers[i].se_expand_b) << a.layers[i].name;
  }
  EXPECT_THROW(efficientnet_b4(SafetensorsFile{}), Error);
}

TEST(ScoringEfficientNetB4, FirstBlockMatchesDirectPytorchSemantics) {
  // Stem + block 0 recomputed from the raw (unfolded) tensors with efficientnet_pytorch's
  // order of operations, at 40 px to stay fast.
  const SafetensorsFile w = efficientnet_b4_random_weights(3);
  const Network net = efficientnet_b4(w);
  Tensor in(3, 40, 40);
  for (size_t i = 0; i < in.data.size(); ++i) in.data[i] = std::sin(0.37f * static_cast<float>(i));
  const auto r = forward_reference(net, in, true);
  const Tensor& got = r.layers[net.find_layer("_blocks.0._project_conv")];

  auto bn = [&](std::vector<double>& x, int c, int hw, const std::string& p) {
    for (int ch = 0; ch < c; ++ch)
      for (int i = 0; i < hw; ++i) {
        double& v = x[static_cast<size_t>(ch) * hw + i];
        v = w.get(p + ".weight").values[ch] * (v - w.get(p + ".running_mean").values[ch]) /
                std::sqrt(w.get(p + ".running_var").values[ch] + 1e-3) +
            w.get(p + ".bias").values[ch];
      }
  };
  auto swish = [](double v) { return v / (1 + std::exp(-v)); };
  // Stem: pad (0,1) on 3x3 stride 2 -> 20x20x48.
  const int s = 20;
  std::vector<double> stem(48 * s * s, 0.0);
  const auto& ks = w.get("_conv_stem.weight").values;
  for (int o = 0; o < 48; ++o)
    for (int y = 0; y < s; ++y)
      for (int x = 0; x < s; ++x)
        for (int c = 0; c < 3; ++c)
          for (int ky = 0; ky < 3; ++ky)
            for (int kx = 0; kx < 3; ++kx) {
              const int iy = 2 * y + ky, ix = 2 * x + kx;
              if (iy < 40 && ix < 40) stem[(o * s + y) * s + x] += ks[((o * 3 + c) * 3 + ky) * 3 + kx] * in.at(c, iy, ix);
            }
  bn(stem, 48, s * s, "_bn0");
  for (double& v : stem) v = swish(v);
  // Depthwise 3x3, pad 1.
  std::vector<double> dw(48 * s * s, 0.0);
  const auto& kd = w.get("_blocks.0._depthwise_conv.weight").values;
  for (int c = 0; c < 48; ++c)
    for (int y = 0; y < s; ++y)
      for (int x = 0; x < s; ++x)
        for (int ky = 0; ky < 3; ++ky)
          for (int kx = 0; kx < 3; ++kx) {
            const int iy = y + ky - 1, ix = x + kx - 1;
            if (iy >= 0 && iy < s && ix >= 0 && ix < s) dw[(c * s + y) * s + x] += kd[c * 9 + ky * 3 + kx] * stem[(c * s + iy) * s + ix];
          }
  bn(dw, 48, s * s, "_blocks.0._bn1");
  for (double& v : dw) v = swish(v);
  // Squeeze-excitation 48 -> 12 -> 48.
  std::vector<double> pooled(48, 0.0), sq(12), gate(48);
  for (int c = 0; c < 48; ++c) {
    for (int i = 0; i < s * s; ++i) pooled[c] += dw[c * s * s + i];
    pooled[c] /= s * s;
  }
  for (int j = 0; j < 12; ++j) {
    double a = w.get("_blocks.0._se_reduce.bias").values[j];
    for (int c = 0; c < 48; ++c) a += w.get("_blocks.0._se_reduce.weight").values[j * 48 + c] * pooled[c];
    sq[j] = swish(a);
  }
  for (int c = 0; c < 48; ++c) {
    double a = w.get("_blocks.0._se_expand.bias").values[c];
    for (int j = 0; j < 12; ++j) a += w.get("_blocks.0._se_expand.weight").values[c * 12 + j] * sq[j];
    gate[c] = 1 / (1 + std::exp(-a));
  }
  // Project 48 -> 24 + BN.
  std::vector<double> out(24 * s * s, 0.0);
  const auto& kp = w.get("_blocks.0._project_conv.weight").values;
  for (int o = 0; o < 24; ++o)
    for (int c = 0; c < 48; ++c)
      for (int i = 0; i < s * s; ++i) out[o * s * s + i] += kp[o * 48 + c] * dw[c * s * s + i] * gate[c];
  bn(out, 24, s * s, "_blocks.0._bn2");

  ASSERT_EQ(got.data.size(), out.size());
  std::vector<float> want(out.begin(), out.end());
  EXPECT_LT(relative_l2(got.data, want), 1e-5);
}
