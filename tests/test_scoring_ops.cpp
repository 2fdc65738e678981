// Every op of the reference CNN and of the anomaly map on tiny hand-computed cases.
#include <gtest/gtest.h>

#include <cmath>
#include <algorithm>
#include <random>
#include <span>
#include <string>
#include <vector>

#include "engine/core/error.hpp"
#include "scoring/anomaly_map.hpp"
#include "scoring/cnn/network.hpp"
#include "scoring/cnn/reference_cnn.hpp"

using namespace splatpose;
using namespace splatpose::scoring;

namespace {

// 1..n*n row-major in one channel, or `channels` copies.
Tensor ramp(int n, int channels = 1, float start = 1.0f) {
  Tensor t(channels, n, n);
  for (int c = 0; c < channels; ++c)
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x) t.at(c, y, x) = start + static_cast<float>(y * n + x);
  return t;
}

Layer conv_layer(OpType type, int in, int out, int k, int stride, Padding pad, std::vector<float> w,
                 std::vector<float> b = {}) {
  Layer l;
  l.name = "test";
  l.type = type;
  l.inputs = {kNetworkInput};
  l.in_channels = in;
  l.out_channels = out;
  l.kernel = k;
  l.stride = stride;
  l.pad = pad;
  l.weights = std::move(w);
  l.bias = std::move(b);
  return l;
}

Tensor run(const Layer& l, const Tensor& in) { return run_layer_reference(l, {&in}); }

float sigmoid(double x) { return static_cast<float>(1.0 / (1.0 + std::exp(-x))); }

}  // namespace

TEST(ScoringOps, ConvWithStride1AndPadding1SumsTheWindow) {
  const Layer l = conv_layer(OpType::Conv2d, 1, 1, 3, 1, {1, 1, 1, 1}, std::vector<float>(9, 1.0f), {0.5f});
  const Tensor out = run(l, ramp(3));
  ASSERT_EQ(out.height, 3);
  ASSERT_EQ(out.width, 3);
  EXPECT_FLOAT_EQ(out.at(0, 0, 0), 1 + 2 + 4 + 5 + 0.5f);
  EXPECT_FLOAT_EQ(out.at(0, 0, 1), 1 + 2 + 3 + 4 + 5 + 6 + 0.5f);
  EXPECT_FLOAT_EQ(out.at(0, 1, 1), 45.5f);
  EXPECT_FLOAT_EQ(out.at(0, 2, 2), 5 + 6 + 8 + 9 + 0.5f);
}

TEST(ScoringOps, ConvIsCrossCorrelationWithOihwLayout) {
  // Weight at (ky=1, kx=2) of input channel 1 reads in(c=1, y, x+1); channel 0 weight at
  // (ky=0, kx=1) reads in(c=0, y-1, x).
  std::vector<float> w(2 * 9, 0.0f);
  w[0 * 9 + 0 * 3 + 1] = 1.0f;
  w[1 * 9 + 1 * 3 + 2] = 10.0f;
  const Layer l = conv_layer(OpType::Conv2d, 2, 1, 3, 1, {1, 1, 1, 1}, w);
  Tensor in = ramp(3, 2);
  for (float& v : std::span(in.plane(1), 9)) v *= 2;
  const Tensor out = run(l, in);
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 3; ++x) {
      const float up = y > 0 ? in.at(0, y - 1, x) : 0.0f;
      const float right = x < 2 ? in.at(1, y, x + 1) : 0.0f;
      EXPECT_FLOAT_EQ(out.at(0, y, x), up + 10 * right) << y << "," << x;
    }
}

TEST(ScoringOps, ConvStride2KerasAndSymmetricPadding) {
  const Tensor in = ramp(4, 1, 0.0f);  // 0..15
  // Keras ZeroPadding2D((0,1),(0,1)) + valid: pads bottom/right only.
  const Layer keras = conv_layer(OpType::Conv2d, 1, 1, 3, 2, {0, 0, 1, 1}, std::vector<float>(9, 1.0f));
  const Tensor a = run(keras, in);
  ASSERT_EQ(a.height, 2);
  ASSERT_EQ(a.width, 2);
  EXPECT_FLOAT_EQ(a.at(0, 0, 0), 45);
  EXPECT_FLOAT_EQ(a.at(0, 0, 1), 39);
  EXPECT_FLOAT_EQ(a.at(0, 1, 0), 66);
  EXPECT_FLOAT_EQ(a.at(0, 1, 1), 50);
  // PyTorch-style padding 1 on all sides.
  const Layer sym = conv_layer(OpType::Conv2d, 1, 1, 3, 2, {1, 1, 1, 1}, std::vector<float>(9, 1.0f));
  const Tensor b = run(sym, in);
  ASSERT_EQ(b.height, 2);
  EXPECT_FLOAT_EQ(b.at(0, 0, 0), 0 + 1 + 4 + 5);
  EXPECT_FLOAT_EQ(b.at(0, 1, 1), 90);
}

TEST(ScoringOps, OutputSizesAndSamePaddingMatchTensorFlow) {
  EXPECT_EQ(conv_output_size(224, 3, 2, 0, 1), 112);
  EXPECT_EQ(conv_output_size(56, 5, 2, 2, 2), 28);
  EXPECT_EQ(conv_output_size(2, 5, 1, 0, 0), 0);
  EXPECT_EQ(same_padding(224, 3, 2), (std::array<int, 2>{0, 1}));
  EXPECT_EQ(same_padding(380, 3, 2), (std::array<int, 2>{0, 1}));
  EXPECT_EQ(same_padding(95, 5, 2), (std::array<int, 2>{2, 2}));
  EXPECT_EQ(same_padding(56, 5, 2), (std::array<int, 2>{1, 2}));  // why B4's static 380 padding differs
  EXPECT_EQ(same_padding(17, 3, 1), (std::array<int, 2>{1, 1}));
  EXPECT_EQ(same_padding(7, 1, 1), (std::array<int, 2>{0, 0}));
}

TEST(ScoringOps, Depthwise3x3AndStride2_5x5) {
  std::vector<float> w(18, 0.0f);
  for (int i = 0; i < 9; ++i) w[i] = 1.0f;
  w[9 + 4] = 2.0f;  // channel 1: centre tap only
  const Layer l3 = conv_layer(OpType::Depthwise, 2, 2, 3, 1, {1, 1, 1, 1}, w, {0.0f, -1.0f});
  const Tensor in = ramp(3, 2);
  const Tensor a = run(l3, in);
  EXPECT_FLOAT_EQ(a.at(0, 0, 0), 12);
  EXPECT_FLOAT_EQ(a.at(0, 1, 1), 45);
  for (int y = 0; y < 3; ++y)
    for (int x = 0; x < 3; ++x) EXPECT_FLOAT_EQ(a.at(1, y, x), 2 * in.at(1, y, x) - 1);

  const Layer l5 = conv_layer(OpType::Depthwise, 1, 1, 5, 2, {2, 2, 2, 2}, std::vector<float>(25, 1.0f));
  const Tensor b = run(l5, ramp(5));  // 1..25
  ASSERT_EQ(b.height, 3);
  ASSERT_EQ(b.width, 3);
  EXPECT_FLOAT_EQ(b.at(0, 0, 0), 63);
  EXPECT_FLOAT_EQ(b.at(0, 1, 1), 325);
  EXPECT_FLOAT_EQ(b.at(0, 2, 2), 171);
}

TEST(ScoringOps, PointwiseMixesChannelsPerPixel) {
  Tensor in(2, 2, 3);
  for (float& v : std::span(in.plane(0), 6)) v = 1.0f;
  for (float& v : std::span(in.plane(1), 6)) v = 2.0f;
  const Layer l = conv_layer(OpType::Pointwise, 2, 3, 1, 1, {}, {1, 10, -1, 0.5f, 0, 0}, {0, 1, 7});
  const Tensor out = run(l, in);
  ASSERT_EQ(out.channels, 3);
  for (int p = 0; p < 6; ++p) {
    EXPECT_FLOAT_EQ(out.plane(0)[p], 21);
    EXPECT_FLOAT_EQ(out.plane(1)[p], 1);
    EXPECT_FLOAT_EQ(out.plane(2)[p], 7);
  }
}

TEST(ScoringOps, BatchNormFoldsIntoWeightsAndBias) {
  // By hand: w 2, gamma 3, beta 1, mean 0.5, var 4 - eps -> scale 1.5, w' 3, b' 0.25.
  Layer one = conv_layer(OpType::Pointwise, 1, 1, 1, 1, {}, {2.0f});
  fold_batch_norm(one, {3.0f}, {1.0f}, {0.5f}, {4.0f - 1e-3f}, 1e-3f);
  EXPECT_FLOAT_EQ(one.weights[0], 3.0f);
  EXPECT_FLOAT_EQ(one.bias.at(0), 0.25f);

  // And on a real conv: folded output == BN applied to the unfolded output.
  std::mt19937 gen(3);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  std::vector<float> w(2 * 3 * 9), b(2);
  for (float& v : w) v = u(gen);
  for (float& v : b) v = u(gen);
  Tensor in(3, 5, 5);
  for (float& v : in.data) v = u(gen);
  const Layer plain = conv_layer(OpType::Conv2d, 3, 2, 3, 1, {1, 1, 1, 1}, w, b);
  Layer folded = plain;
  const std::vector<float> gamma{0.7f, 1.3f}, beta{0.1f, -0.2f}, mean{0.3f, -0.4f}, var{0.5f, 2.0f};
  fold_batch_norm(folded, gamma, beta, mean, var);
  const Tensor ref = run(plain, in), got = run(folded, in);
  for (int c = 0; c < 2; ++c)
    for (int p = 0; p < 25; ++p) {
      const float want = gamma[c] * (ref.plane(c)[p] - mean[c]) / std::sqrt(var[c] + 1e-3f) + beta[c];
      EXPECT_NEAR(got.plane(c)[p], want, 1e-5f);
    }
  Layer wrong = folded;
  EXPECT_THROW(fold_batch_norm(wrong, {1.0f}, {0.0f}, {0.0f}, {1.0f}), Error);
}

TEST(ScoringOps, Relu6AndSwishMatchHandValues) {
  EXPECT_EQ(apply_activation(Activation::Relu6, -1.0f), 0.0f);
  EXPECT_EQ(apply_activation(Activation::Relu6, 3.0f), 3.0f);
  EXPECT_EQ(apply_activation(Activation::Relu6, 7.0f), 6.0f);
  EXPECT_FLOAT_EQ(apply_activation(Activation::Swish, 1.0f), 0.7310585786f);
  EXPECT_FLOAT_EQ(apply_activation(Activation::Swish, -2.0f), -0.2384058440f);
  EXPECT_EQ(apply_activation(Activation::Swish, 0.0f), 0.0f);

  // Fused into a conv (after the bias) and as a standalone layer.
  Tensor in(1, 1, 4);
  in.data = {-3.0f, 0.5f, 5.0f, 9.0f};
  Layer fused = conv_layer(OpType::Pointwise, 1, 1, 1, 1, {}, {1.0f}, {1.0f});
  fused.activation = Activation::Relu6;
  EXPECT_EQ(run(fused, in).data, (std::vector<float>{0.0f, 1.5f, 6.0f, 6.0f}));
  Layer act;
  act.type = OpType::Activation;
  act.activation = Activation::Swish;
  act.inputs = {kNetworkInput};
  act.in_channels = act.out_channels = 1;
  const Tensor s = run(act, in);
  for (int i = 0; i < 4; ++i) EXPECT_FLOAT_EQ(s.data[i], in.data[i] * sigmoid(in.data[i]));
}

TEST(ScoringOps, SqueezeExciteGatesEachChannel) {
  Tensor in(2, 1, 2);
  in.data = {1.0f, 3.0f, 2.0f, 2.0f};  // channel means 2 and 2
  Layer l;
  l.type = OpType::SqueezeExcite;
  l.inputs = {kNetworkInput};
  l.in_channels = l.out_channels = 2;
  l.se_channels = 1;
  l.activation = Activation::Swish;
  l.se_reduce_w = {1.0f, -0.5f};
  l.se_reduce_b = {0.5f};
  l.se_expand_w = {2.0f, -1.0f};
  l.se_expand_b = {0.0f, 1.0f};
  // squeezed = swish(2 - 1 + 0.5) = swish(1.5); gates = sigmoid(2 s), sigmoid(1 - s).
  const double s = 1.5 * sigmoid(1.5);
  const Tensor out = run(l, in);
  EXPECT_FLOAT_EQ(out.data[0], 1.0f * sigmoid(2 * s));
  EXPECT_FLOAT_EQ(out.data[1], 3.0f * sigmoid(2 * s));
  EXPECT_FLOAT_EQ(out.data[2], 2.0f * sigmoid(1 - s));
  EXPECT_FLOAT_EQ(out.data[3], 2.0f * sigmoid(1 - s));
}

TEST(ScoringOps, ResidualAddAndForwardWiring) {
  // input -> pointwise x2 -> add(input, that) = 3 * input; tap on the add.
  Network net;
  net.name = "tiny";
  net.input.size = 2;
  net.input_channels = 1;
  net.layers.push_back(conv_layer(OpType::Pointwise, 1, 1, 1, 1, {}, {2.0f}));
  Layer add;
  add.name = "add";
  add.type = OpType::Add;
  add.inputs = {kNetworkInput, 0};
  add.in_channels = add.out_channels = 1;
  net.layers.push_back(add);
  net.taps = {{"sum", 1}};
  net.validate();
  Tensor in(1, 2, 2);
  in.data = {1, -2, 3, 0.5f};
  const auto r = forward_reference(net, in, true);
  ASSERT_EQ(r.taps.size(), 1u);
  EXPECT_EQ(r.taps[0].data, (std::vector<float>{3, -6, 9, 1.5f}));
  EXPECT_EQ(r.layers.size(), 2u);
  EXPECT_EQ(net.tap_shapes(2, 2), (std::vector<Shape>{{1, 2, 2}}));

  Tensor other(1, 1, 2);
  EXPECT_THROW(run_layer_reference(add, {&in, &other}), Error);
  net.layers[1].inputs = {0, 1};  // reads itself: not topological
  EXPECT_THROW(net.validate(), Error);
}

TEST(ScoringOps, NetworkValidateCatchesInconsistencies) {
  Network net;
  net.name = "bad";
  net.layers.push_back(conv_layer(OpType::Conv2d, 3, 4, 3, 1, {1, 1, 1, 1}, std::vector<float>(4 * 3 * 9)));
  net.taps = {{"t", 0}};
  EXPECT_NO_THROW(net.validate());
  net.layers[0].weights.pop_back();
  EXPECT_THROW(net.validate(), Error);
  net.layers[0].weights.push_back(0);
  net.layers[0].in_channels = 2;
  EXPECT_THROW(net.validate(), Error);
  net.layers[0].in_channels = 3;
  net.layers[0].type = OpType::Pointwise;  // 3x3 weights on a pointwise
  EXPECT_THROW(net.validate(), Error);
}

TEST(ScoringOps, PrepareInputNormalises) {
  Image img(10, 6, 3);
  for (int y = 0; y < 6; ++y)
    for (int x = 0; x < 10; ++x) {
      img.at(x, y, 0) = 0.5f;
      img.at(x, y, 1) = 1.0f;
      img.at(x, y, 2) = 0.0f;
    }
  const Tensor a = prepare_input(img, InputSpec{8});
  ASSERT_EQ(a.channels, 3);
  ASSERT_EQ(a.height, 8);
  ASSERT_EQ(a.width, 8);
  EXPECT_NEAR(a.at(0, 3, 3), (0.5f - 0.485f) / 0.229f, 1e-5f);
  EXPECT_NEAR(a.at(1, 0, 7), (1.0f - 0.456f) / 0.224f, 1e-5f);
  EXPECT_NEAR(a.at(2, 7, 0), -0.406f / 0.225f, 1e-5f);
  InputSpec keras = keras_minus1_1_input();
  keras.size = 8;
  const Tensor b = prepare_input(img, keras);
  EXPECT_NEAR(b.at(0, 4, 4), 0.0f, 1e-6f);
  EXPECT_NEAR(b.at(1, 4, 4), 1.0f, 1e-6f);
  EXPECT_NEAR(b.at(2, 4, 4), -1.0f, 1e-6f);
  EXPECT_THROW(prepare_input(Image(4, 4, 4), keras), Error);
}

TEST(ScoringOps, BilinearResizeAlignCornersFalse) {
  // torch.nn.functional.interpolate([[1,2],[3,4]], size=4, mode="bilinear", align_corners=False)
  const auto up = resize_bilinear({1, 2, 3, 4}, 2, 2, 4, 4);
  const std::vector<float> want = {1,   1.25f, 1.75f, 2,    1.5f, 1.75f, 2.25f, 2.5f,
                                   2.5f, 2.75f, 3.25f, 3.5f, 3,    3.25f, 3.75f, 4};
  ASSERT_EQ(up.size(), want.size());
  for (size_t i = 0; i < want.size(); ++i) EXPECT_FLOAT_EQ(up[i], want[i]) << i;
  // Same size is the identity; 1 px broadcasts; 4 -> 2 averages pairs (no antialias needed).
  EXPECT_EQ(resize_bilinear({1, 2, 3}, 1, 3, 1, 3), (std::vector<float>{1, 2, 3}));
  EXPECT_EQ(resize_bilinear({5}, 1, 1, 2, 3), std::vector<float>(6, 5.0f));
  EXPECT_EQ(resize_bilinear({1, 3, 5, 9}, 1, 4, 1, 2), (std::vector<float>{2, 7}));
  EXPECT_THROW(resize_bilinear({1, 2}, 1, 3, 2, 2), Error);
}

TEST(ScoringOps, GaussianKernelAndReflectBlur) {
  const auto k = gaussian_kernel(9, 4.0f);
  ASSERT_EQ(k.size(), 9u);
  double sum = 0;
  for (float v : k) sum += v;
  EXPECT_NEAR(sum, 1.0, 1e-6);
  for (int i = 0; i < 4; ++i) EXPECT_FLOAT_EQ(k[i], k[8 - i]);
  EXPECT_NEAR(k[4] / k[0], std::exp(16.0 / 32.0), 1e-5);

  const int n = 15;
  // Constant stays constant.
  for (float v : gaussian_blur(std::vector<float>(n * n, 2.5f), n, n)) EXPECT_NEAR(v, 2.5f, 1e-5f);
  // Impulse in the middle -> outer product of the kernel.
  std::vector<float> impulse(n * n, 0.0f);
  impulse[7 * n + 7] = 1.0f;
  const auto b = gaussian_blur(impulse, n, n);
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x) {
      const int dy = y - 7, dx = x - 7;
      const float want = std::abs(dy) <= 4 && std::abs(dx) <= 4 ? k[dy + 4] * k[dx + 4] : 0.0f;
      EXPECT_NEAR(b[y * n + x], want, 1e-7f);
    }
  // Reflect (not edge-repeating): an impulse at column 1 is seen by output column 0
  // twice, through offsets -1 (reflected) and +1; output column 1 through 0 and -2 (col -1).
  std::vector<float> edge(n, 0.0f);
  edge[1] = 1.0f;
  const auto e = gaussian_blur(edge, 1, n);
  EXPECT_NEAR(e[0], 2 * k[3], 1e-7f);
  EXPECT_NEAR(e[1], k[4] + k[2], 1e-7f);
  // Reflect of column 0: seen once by output column 0.
  std::vector<float> edge0(n, 0.0f);
  edge0[0] = 1.0f;
  EXPECT_NEAR(gaussian_blur(edge0, 1, n)[0], k[4], 1e-7f);
  EXPECT_THROW(gaussian_kernel(8, 4.0f), Error);
}

TEST(ScoringOps, SquaredDifferenceSumsOverChannels) {
  Tensor a(2, 1, 2), b(2, 1, 2);
  a.data = {1, 2, 3, 4};
  b.data = {0, 2, 1, 7};
  EXPECT_EQ(squared_difference(a, b), (std::vector<float>{1 + 4, 0 + 9}));
  EXPECT_THROW(squared_difference(a, Tensor(1, 1, 2)), Error);
}

TEST(ScoringOps, SquaredDifferenceMinOverShiftsOfTheRender) {
  // One channel, 1 x 4: the render is the query shifted right by one position.
  Tensor q(1, 1, 4), r(1, 1, 4);
  q.data = {1, 5, 2, 8};
  r.data = {0, 1, 5, 2};
  EXPECT_EQ(squared_difference_min_shift(q, r, 0), squared_difference(q, r));
  // Shifts -1, 0, +1 read r at x-1, x, x+1 (clamped): x = 0, 1, 2 find their match at +1;
  // x = 3 reads 5, 2, 2: min(9, 36, 36) = 9.
  EXPECT_EQ(squared_difference_min_shift(q, r, 1), (std::vector<float>{0, 0, 0, 9}));
  // Channels are summed before the minimum: one shift for all of them.
  Tensor q2(2, 1, 2), r2(2, 1, 2);
  q2.data = {0, 0, 0, 0};
  r2.data = {1, 0, 0, 1};  // channel 0 matches at x=1, channel 1 at x=0
  EXPECT_EQ(squared_difference_min_shift(q2, r2, 1), (std::vector<float>{1, 1}));
  EXPECT_THROW(squared_difference_min_shift(q, r, -1), Error);
  EXPECT_THROW(squared_difference_min_shift(q, Tensor(1, 1, 3), 1), Error);
}

TEST(ScoringMap, FromFeaturesSumsUpsampledTapsThenBlurs) {
  const int s = 16;
  Tensor qi(3, s, s, 0.25f), ri(3, s, s, 0.25f);
  ri.at(1, 3, 5) = 1.25f;  // RGB difference 1 at (x 5, y 3)
  Tensor qt(2, 4, 4, 0.0f), rt(2, 4, 4, 0.0f);
  rt.at(0, 1, 2) = 2.0f;  // tap difference 4 at tap pixel (x 2, y 1)
  const MapOptions splatpose_map{.colour_weight = 0.0f, .subtract_p90 = false};
  const AnomalyMap m = anomaly_map_from_features(qi, ri, {qt}, {rt}, splatpose_map);
  ASSERT_EQ(m.width, s);
  ASSERT_EQ(m.height, s);

  std::vector<float> raw(s * s, 0.0f);
  raw[3 * s + 5] = 1.0f;
  std::vector<float> tap(16, 0.0f);
  tap[1 * 4 + 2] = 4.0f;
  const auto up = resize_bilinear(tap, 4, 4, s, s);
  for (int i = 0; i < s * s; ++i) raw[i] += up[i];
  const auto want = gaussian_blur(raw, s, s);
  float mx = 0;
  for (int i = 0; i < s * s; ++i) {
    EXPECT_NEAR(m.values[i], want[i], 1e-6f);
    mx = std::max(mx, want[i]);
  }
  EXPECT_FLOAT_EQ(m.score, mx);
  EXPECT_THROW(anomaly_map_from_features(qi, ri, {qt}, {}), Error);
}

// ImageNet-normalised 3 x s x s tensor of one RGB colour.
Tensor imagenet_colour(int s, float r, float g, float b) {
  const InputSpec spec = imagenet_input(s);
  Tensor t(3, s, s);
  const float rgb[3] = {r, g, b};
  for (int c = 0; c < 3; ++c)
    for (std::size_t p = 0; p < t.plane_size(); ++p) t.plane(c)[p] = (rgb[c] - spec.mean[c]) / spec.std[c];
  return t;
}

TEST(ScoringMap, ColourTermIsTheSquaredLabDifferenceOfTheBlurredInputs) {
  // Uniform planes: the blur changes nothing, so every pixel is the hand-computed Delta E^2.
  // White is L 100, a b 0; black is all 0: Delta E 100.
  const int s = 8;
  for (float v : colour_difference(Tensor(3, s, s, 1.0f), Tensor(3, s, s, 0.0f), 1.0f)) EXPECT_NEAR(v, 1e4f, 0.5f);
  for (float v : colour_difference(Tensor(3, s, s, 0.4f), Tensor(3, s, s, 0.4f), 1.0f)) EXPECT_EQ(v, 0.0f);
  // Mid grey (0.5) is L 53.39 (CIE 1976 of sRGB 0.5: Y = 0.21404).
  for (float v : colour_difference(Tensor(3, s, s, 0.5f), Tensor(3, s, s, 0.0f), 1.0f))
    EXPECT_NEAR(std::sqrt(v), 53.39f, 0.01f);

  // A colour change the features do not see (identical taps) raises the map by
  // weight x Delta E^2, blurred; the RGB term adds its own part, computed as before.
  Tensor q = imagenet_colour(s, 0.5f, 0.5f, 0.5f), r = q;
  const Tensor stained = imagenet_colour(s, 0.6f, 0.5f, 0.5f);
  for (int c = 0; c < 3; ++c) q.plane(c)[3 * s + 4] = stained.plane(c)[3 * s + 4];
  const Tensor tap(2, 2, 2, 0.5f);
  const AnomalyMap without =
      anomaly_map_from_features(q, r, {tap}, {tap}, MapOptions{.colour_weight = 0.0f, .subtract_p90 = false});
  const MapOptions with{.colour_weight = 5.0f, .colour_sigma = 1.0f, .subtract_p90 = false};
  const AnomalyMap m = anomaly_map_from_features(q, r, {tap}, {tap}, with);
  Tensor q_rgb(3, s, s), r_rgb(3, s, s);
  const InputSpec spec = imagenet_input(s);
  for (int c = 0; c < 3; ++c)
    for (std::size_t p = 0; p < q_rgb.plane_size(); ++p) {
      q_rgb.plane(c)[p] = q.plane(c)[p] * spec.std[c] + spec.mean[c];
      r_rgb.plane(c)[p] = r.plane(c)[p] * spec.std[c] + spec.mean[c];
    }
  std::vector<float> colour = colour_difference(q_rgb, r_rgb, 1.0f);
  for (float& v : colour) v *= 5.0f;
  const std::vector<float> colour_blurred = gaussian_blur(colour, s, s);
  EXPECT_GT(*std::max_element(colour_blurred.begin(), colour_blurred.end()), 1.0f);
  for (int i = 0; i < s * s; ++i) EXPECT_NEAR(m.values[i], without.values[i] + colour_blurred[i], 1e-3f) << i;
  EXPECT_GT(m.score, without.score);
}

TEST(ScoringMap, SubtractP90ShiftsTheMapByItsOwnPercentile) {
  const int s = 20;
  Tensor q(3, s, s, 0.1f), r(3, s, s, 0.1f);
  for (int y = 0; y < s; ++y)
    for (int x = 0; x < s; ++x) r.at(0, y, x) = 0.1f + 0.01f * float(x + y);  // a ramp: distinct values
  r.at(2, 5, 5) = 2.0f;
  const Tensor tap(1, 5, 5, 0.0f);
  const AnomalyMap plain = anomaly_map_from_features(q, r, {tap}, {tap}, MapOptions{.subtract_p90 = false});
  const AnomalyMap m = anomaly_map_from_features(q, r, {tap}, {tap}, MapOptions{});
  // The 90th percentile by hand: the value at index 360 of the 400 sorted values.
  std::vector<float> sorted = plain.values;
  std::sort(sorted.begin(), sorted.end());
  const float p90 = sorted[360];
  EXPECT_EQ(percentile_90(plain.values), p90);
  for (int i = 0; i < s * s; ++i) EXPECT_FLOAT_EQ(m.values[i], plain.values[i] - p90) << i;
  EXPECT_FLOAT_EQ(m.score, plain.score - p90);
  EXPECT_GT(m.score, 0.0f);
  EXPECT_THROW(percentile_90({}), Error);
}

TEST(ScoringMap, MapOptionsAreValidated) {
  EXPECT_NO_THROW(validate(MapOptions{}));
  EXPECT_NO_THROW(validate(MapOptions{.colour_weight = 0.0f}));
  EXPECT_THROW(validate(MapOptions{.colour_weight = -1.0f}), Error);
  EXPECT_THROW(validate(MapOptions{.colour_weight = std::nanf("")}), Error);
  EXPECT_THROW(validate(MapOptions{.colour_weight = 1.0f, .colour_sigma = 0.0f}), Error);
  EXPECT_THROW(validate(MapOptions{.colour_weight = 1.0f, .colour_sigma = 3.0f}), Error);
  EXPECT_EQ(colour_blur_taps(1.0f), 7);
  EXPECT_LE(colour_blur_taps(kMaxColourSigma), 15);
  // The colour metric must be symmetric positive definite.
  EXPECT_NO_THROW(validate(MapOptions{.colour_metric = {2, 1, 0, 1, 2, 0, 0, 0, 1}}));
  EXPECT_THROW(validate(MapOptions{.colour_metric = {2, 1, 0, 0, 2, 0, 0, 0, 1}}), Error);   // not symmetric
  EXPECT_THROW(validate(MapOptions{.colour_metric = {1, 2, 0, 2, 1, 0, 0, 0, 1}}), Error);   // indefinite
  EXPECT_THROW(validate(MapOptions{.colour_metric = {1, 0, 0, 0, 1, 0, 0, 0, 0}}), Error);   // singular
  EXPECT_THROW(validate(MapOptions{.colour_metric = {1, 0, 0, 0, std::nanf(""), 0, 0, 0, 1}}), Error);
}

TEST(ScoringMap, ColourMetricMeasuresTheLabDifference) {
  const int s = 9;
  Tensor q(3, s, s), r(3, s, s);
  for (int c = 0; c < 3; ++c)
    for (std::size_t p = 0; p < q.plane_size(); ++p) {
      q.plane(c)[p] = 0.2f + 0.07f * float((p * (c + 2)) % 9);
      r.plane(c)[p] = 0.3f + 0.05f * float((p * (c + 1)) % 7);
    }
  const Tensor d = lab_difference(q, r, 1.0f);
  ASSERT_EQ(d.channels, 3);
  const ColourMetric m{2.0f, 0.5f, -0.25f, 0.5f, 3.0f, 0.75f, -0.25f, 0.75f, 1.5f};
  const std::vector<float> plain = colour_difference(q, r, 1.0f), metric = colour_difference(q, r, 1.0f, m);
  for (std::size_t p = 0; p < plain.size(); ++p) {
    const double x = d.plane(0)[p], y = d.plane(1)[p], z = d.plane(2)[p];
    EXPECT_NEAR(plain[p], x * x + y * y + z * z, 1e-3 * (1 + plain[p]));
    const double want = 2 * x * x + 3 * y * y + 1.5 * z * z + 2 * (0.5 * x * y - 0.25 * x * z + 0.75 * y * z);
    EXPECT_NEAR(metric[p], want, 1e-3 * (1 + std::abs(want))) << p;
  }
  EXPECT_GT(*std::max_element(plain.begin(), plain.end()), 1.0f) << "the inputs differ";
}

TEST(ScoringMap, ColourWhiteningFromGoodViewsByHand) {
  // Three pixels, d = (2, 0, 0), (0, 1, 0), (0, 0, 1): S = diag(4, 1, 1) / 3, tr S = 2.
  Tensor d(3, 1, 3, 0.0f);
  d.plane(0)[0] = 2;
  d.plane(1)[1] = 1;
  d.plane(2)[2] = 1;
  ColourErrorMoment moment;
  EXPECT_EQ(moment.whitening(), kDeltaE76Metric) << "nothing gathered";
  moment.add(d);
  EXPECT_EQ(moment.pixels(), 3);
  // lambda 0: M = c S^-1 with tr(M S) = tr S, so M = (2/3) diag(3/4, 3, 3) = diag(0.5, 2, 2).
  const ColourMetric exact = moment.whitening(0.0);
  const ColourMetric want0{0.5f, 0, 0, 0, 2, 0, 0, 0, 2};
  for (int k = 0; k < 9; ++k) EXPECT_NEAR(exact[k], want0[k], 1e-6) << k;
  // lambda 0.1: (S + 0.1 * 2/3 I)^-1 = diag(1/1.4, 2.5, 2.5), scaled by 2 / 2.6190476.
  const ColourMetric ridge = moment.whitening(0.1);
  const ColourMetric want1{0.5454545f, 0, 0, 0, 1.9090909f, 0, 0, 0, 1.9090909f};
  for (int k = 0; k < 9; ++k) EXPECT_NEAR(ridge[k], want1[k], 1e-6) << k;
  EXPECT_NO_THROW(validate(MapOptions{.colour_metric = ridge}));

  // Correlated errors: with lambda 0 the metric whitens them, M S = (tr S / 3) I, and the
  // mean of d^T M d over the gathered pixels stays tr S.
  Tensor c(3, 1, 200);
  double sum[3][3] = {};
  for (int p = 0; p < 200; ++p) {
    const double u = std::sin(0.37 * p), v = std::cos(1.3 * p + 0.2), w = std::sin(2.1 * p + 1.0);
    const double x[3] = {3 * u + 0.5 * w, -2 * u + v, 0.3 * w - v};
    for (int i = 0; i < 3; ++i) {
      c.plane(i)[p] = float(x[i]);
      for (int j = 0; j < 3; ++j) sum[i][j] += double(float(x[i])) * float(x[j]) / 200;
    }
  }
  ColourErrorMoment correlated;
  correlated.add(c);
  const ColourMetric m = correlated.whitening(0.0);
  const double trace = sum[0][0] + sum[1][1] + sum[2][2];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double ms = 0;
      for (int k = 0; k < 3; ++k) ms += m[3 * i + k] * sum[k][j];
      EXPECT_NEAR(ms, i == j ? trace / 3 : 0.0, 1e-4 * trace) << i << j;
    }
  ColourErrorMoment none;
  none.add(Tensor(3, 1, 3, 0.0f));
  EXPECT_EQ(none.whitening(), kDeltaE76Metric) << "views that match exactly leave Delta E 1976";
  EXPECT_THROW(none.add(Tensor(2, 1, 3)), Error);
}

namespace {

// Small random two-tap network on 32 px: enough to exercise the full map path quickly.
Network tiny_network() {
  std::mt19937 gen(7);
  std::uniform_real_distribution<float> u(-0.5f, 0.5f);
  auto rnd = [&](size_t n) {
    std::vector<float> v(n);
    for (float& x : v) x = u(gen);
    return v;
  };
  Network net;
  net.name = "tiny";
  net.input.size = 32;
  Layer c = conv_layer(OpType::Conv2d, 3, 8, 3, 2, {0, 0, 1, 1}, rnd(8 * 3 * 9), rnd(8));
  c.activation = Activation::Swish;
  net.layers.push_back(c);
  Layer d = conv_layer(OpType::Depthwise, 8, 8, 3, 2, {0, 0, 1, 1}, rnd(8 * 9), rnd(8));
  d.inputs = {0};
  d.activation = Activation::Relu6;
  net.layers.push_back(d);
  net.taps = {{"s2", 0}, {"s4", 1}};
  net.validate();
  return net;
}

Image smooth_image(int w, int h) {
  Image img(w, h, 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      img.at(x, y, 0) = 0.2f + 0.5f * x / w;
      img.at(x, y, 1) = 0.3f + 0.4f * y / h;
      img.at(x, y, 2) = 0.5f;
    }
  return img;
}

}  // namespace

TEST(ScoringMap, IdenticalImagesGiveZeroEverywhere) {
  const Network net = tiny_network();
  const Image img = smooth_image(40, 40);
  const AnomalyMap m = anomaly_map_reference(net, img, img);
  ASSERT_EQ(m.width, 32);
  for (float v : m.values) ASSERT_EQ(v, 0.0f);
  EXPECT_EQ(m.score, 0.0f);
}

TEST(ScoringMap, PlantedPatchLightsUpWhereItWasPlanted) {
  const Network net = tiny_network();
  const Image render = smooth_image(32, 32);
  Image query = render;
  for (int y = 20; y < 25; ++y)
    for (int x = 5; x < 10; ++x) {
      query.at(x, y, 0) = 1.0f;
      query.at(x, y, 1) = 0.0f;
      query.at(x, y, 2) = 0.0f;
    }
  const AnomalyMap m = anomaly_map_reference(net, query, render);
  const auto peak = std::max_element(m.values.begin(), m.values.end()) - m.values.begin();
  const int px = static_cast<int>(peak % m.width), py = static_cast<int>(peak / m.width);
  EXPECT_GE(px, 5);
  EXPECT_LT(px, 10);
  EXPECT_GE(py, 20);
  EXPECT_LT(py, 25);
  EXPECT_GT(m.score, 1.0f);
  // Far from the patch (beyond blur + receptive field) the map stays near zero.
  EXPECT_LT(m.at(30, 2), 1e-3f * m.score);
}
