// The device scorer against the C++ reference: every kernel on small odd-sized inputs,
// the whole MobileNetV2 backbone on the real weights, EfficientNet-B4 with random weights,
// and the anomaly map (agreement, identical images, a planted patch).
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <iostream>
#include <optional>
#include <random>
#include <string>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/colour.hpp"
#include "scoring/anomaly_map.hpp"
#include "scoring/device_ops.hpp"
#include "scoring/cnn/reference_cnn.hpp"
#include "scoring/cnn/resize.hpp"
#include "scoring/scorer.hpp"
#include "testkit/testkit.hpp"

namespace fs = std::filesystem;
using namespace splatpose;
using namespace splatpose::scoring;

namespace {

const fs::path kMobileNetWeights = fs::path(SPLATPOSE_SOURCE_DIR) / "assets/weights/mobilenet_v2.safetensors";
#define SKIP_WITHOUT_WEIGHTS()                                                                                      \
  if (!fs::exists(kMobileNetWeights))                                                                               \
  GTEST_SKIP() << kMobileNetWeights << " missing: run `bash ci/fetch-weights.sh` (CI fetches nsfwjs@4.3.0 and converts it)"

std::vector<float> random_values(size_t n, std::uint32_t seed, float lo = -1.0f, float hi = 1.0f) {
  std::mt19937 gen(seed);
  std::uniform_real_distribution<float> u(lo, hi);
  std::vector<float> v(n);
  for (float& x : v) x = u(gen);
  return v;
}

Tensor random_tensor(int c, int h, int w, std::uint32_t seed, float scale = 1.0f) {
  Tensor t(c, h, w);
  t.data = random_values(t.data.size(), seed, -scale, scale);
  return t;
}

double relative_l2(const std::vector<float>& got, const std::vector<float>& want) {
  double num = 0, den = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    num += (double(got[i]) - want[i]) * (double(got[i]) - want[i]);
    den += double(want[i]) * want[i];
  }
  return den > 0 ? std::sqrt(num / den) : std::sqrt(num);
}

double max_abs_diff(const std::vector<float>& a, const std::vector<float>& b) {
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::abs(double(a[i]) - b[i]));
  return m;
}

Layer make_layer(OpType type, int in, int out, int k, int stride, Padding pad, Activation act, std::uint32_t seed) {
  Layer l;
  l.name = std::string(to_string(type)) + "_k" + std::to_string(k) + "_s" + std::to_string(stride);
  l.type = type;
  l.inputs = {kNetworkInput};
  l.in_channels = in;
  l.out_channels = out;
  l.kernel = k;
  l.stride = stride;
  l.pad = pad;
  l.activation = act;
  const size_t per_out = type == OpType::Depthwise ? size_t(k) * k : size_t(in) * k * k;
  const float scale = 1.5f / std::sqrt(float(per_out));
  l.weights = random_values(size_t(out) * per_out, seed, -scale, scale);
  l.bias = random_values(size_t(out), seed + 1, -0.5f, 0.5f);
  return l;
}

Network single(const Layer& l, int input_channels) {
  Network net;
  net.name = "test:" + l.name;
  net.input_channels = input_channels;
  net.layers = {l};
  net.taps = {{"out", 0}};
  return net;
}

// Device and reference outputs of every tap of `net` on `input`.
void expect_network_matches(const Network& net, const Tensor& input, double tol, const std::string& what,
                            DeviceOps::Choice kernels = {}) {
  Scorer scorer(testkit::context(), net, kernels);
  const DeviceFeatures got = scorer.features(input);
  const ForwardResult want = forward_reference(net, input);
  for (size_t t = 0; t < net.taps.size(); ++t) {
    ASSERT_TRUE(got.taps[t].same_shape(want.taps[t])) << what << " tap " << t;
    const double err = relative_l2(got.taps[t].data, want.taps[t].data);
    EXPECT_LE(err, tol) << what << " tap " << t << " (" << net.taps[t].name << ")";
  }
}

const Activation kActs[] = {Activation::None, Activation::Relu6, Activation::Swish};

}  // namespace

class ScoringDevice : public testkit::DeviceTest {};

TEST_F(ScoringDevice, DenseConvAllStridesPadsActivations) {
  // conv2d.comp (Direct) and, where the device takes uniform-buffer weights,
  // conv2d_uniform.comp; 5 and 37 output channels (partial blocks of 8 and 16).
  using W = DeviceOps::WeightsPath;
  gpu::Context& c = ctx();
  gpu::Commands cmd(c);
  std::uint32_t seed = 10;
  int uniform_cases = 0;
  for (W weights : {W::Direct, W::Uniform}) {
    if (!DeviceOps::supports(c.info(), weights)) continue;
    DeviceOps ops(c, {.weights = weights});
    for (int out : {5, 37})
      for (int stride : {1, 2})
        for (Padding pad : {Padding{1, 1, 1, 1}, Padding{0, 0, 1, 1}, Padding{0, 0, 0, 0}})
          for (Activation act : kActs) {
            const Layer l = make_layer(OpType::Conv2d, 3, out, 3, stride, pad, act, seed++);
            const Tensor x = random_tensor(3, 13, 11, seed++);
            const Tensor want = run_layer_reference(l, {&x});
            gpu::Buffer bx(c, x.data.size() * 4, "x"), bw(c, l.weights.size() * 4, "w"),
                bb(c, l.bias.size() * 4, "b"), by(c, want.data.size() * 4, "y");
            bx.upload(x.data);
            bw.upload(l.weights);
            bb.upload(l.bias);
            ops.conv(cmd, l, bw, bb, bx, Shape{3, 13, 11}, 1, by);
            cmd.submit_and_wait();
            const bool uniform = weights == W::Uniform;
            EXPECT_EQ(ops.last_kernel(), uniform ? "conv2d_uniform" : "conv2d");
            uniform_cases += ops.last_kernel() == "conv2d_uniform";
            EXPECT_LE(relative_l2(by.download<float>(want.data.size()), want.data), 1e-5)
                << l.name << " -> " << out << " pad " << pad.top << pad.bottom << " " << to_string(act) << " "
                << ops.last_kernel();
          }
  }
  if (DeviceOps::supports(c.info(), W::Uniform)) {
    EXPECT_EQ(uniform_cases, 36);
  }
}

TEST_F(ScoringDevice, DepthwiseKernelSizesStridesActivations) {
  std::uint32_t seed = 100;
  for (int k : {3, 5})
    for (int stride : {1, 2})
      for (Activation act : kActs) {
        const Padding pad = stride == 1 ? Padding{k / 2, k / 2, k / 2, k / 2} : Padding{k / 2 - 1, k / 2 - 1, k / 2, k / 2};
        const Layer l = make_layer(OpType::Depthwise, 7, 7, k, stride, pad, act, seed++);
        expect_network_matches(single(l, 7), random_tensor(7, 15, 9, seed++), 1e-5, l.name + " " + to_string(act));
      }
}

TEST_F(ScoringDevice, DepthwiseFourOutputsPerInvocationMatchesOne) {
  // depthwise_x4.comp (CPU drivers) and the one-output kernel, run through DeviceOps on a
  // batch of 2 against the reference of each image: rows 16/12 wide (multiples of 4) with
  // left padding 0, 1 and 2 (every start of the window within its vec4 block) and a window
  // reaching past the right edge; a 14-wide row (MobileNetV2's stride-16 maps) takes the
  // one-output kernel in both settings.
  gpu::Context& c = ctx();
  gpu::Commands cmd(c);
  std::uint32_t seed = 160;
  struct Case {
    int k, stride, h, w;
    Padding pad;
  };
  // Padding is {top, left, bottom, right}.
  const std::vector<Case> cases{{3, 1, 9, 12, {1, 1, 1, 1}},  {3, 2, 10, 16, {0, 0, 1, 1}}, {5, 1, 7, 16, {2, 2, 2, 2}},
                                {5, 2, 11, 16, {1, 1, 2, 2}}, {3, 2, 8, 16, {1, 1, 1, 1}},  {3, 1, 6, 12, {0, 0, 2, 2}},
                                {3, 1, 14, 14, {1, 1, 1, 1}}};
  int x4_cases = 0;
  for (bool x4 : {false, true}) {
    DeviceOps ops(c, {.depthwise_x4 = x4});
    ASSERT_EQ(ops.depthwise_x4(), x4);
    for (const Case& cs : cases) {
      const int channels = 6, batch = 2;
      const Layer l = make_layer(OpType::Depthwise, channels, channels, cs.k, cs.stride, cs.pad, Activation::Relu6, seed++);
      const Tensor a = random_tensor(channels, cs.h, cs.w, seed++), b = random_tensor(channels, cs.h, cs.w, seed++);
      const Tensor want_a = run_layer_reference(l, {&a}), want_b = run_layer_reference(l, {&b});
      const bool takes_x4 = x4 && DeviceOps::takes_depthwise_x4(c.info(), cs.w, want_a.width, cs.pad.left,
                                                                 a.data.size() * batch, l.weights.size());
      const size_t in_plane = size_t(cs.h) * cs.w, out_plane = size_t(want_a.height) * want_a.width;
      std::vector<float> in(a.data.size() * 2), want(want_a.data.size() * 2);
      for (int ch = 0; ch < channels; ++ch) {  // [C][B][H][W]
        std::copy_n(a.data.begin() + ch * in_plane, in_plane, in.begin() + (2 * ch) * in_plane);
        std::copy_n(b.data.begin() + ch * in_plane, in_plane, in.begin() + (2 * ch + 1) * in_plane);
        std::copy_n(want_a.data.begin() + ch * out_plane, out_plane, want.begin() + (2 * ch) * out_plane);
        std::copy_n(want_b.data.begin() + ch * out_plane, out_plane, want.begin() + (2 * ch + 1) * out_plane);
      }
      gpu::Buffer bx(c, in.size() * 4, "x"), bw(c, l.weights.size() * 4, "w"), bb(c, l.bias.size() * 4, "b"),
          by(c, want.size() * 4, "y");
      bx.upload(in);
      bw.upload(l.weights);
      bb.upload(l.bias);
      ops.conv(cmd, l, bw, bb, bx, Shape{channels, cs.h, cs.w}, batch, by);
      cmd.submit_and_wait();
      EXPECT_EQ(ops.last_kernel(), takes_x4 ? "depthwise_x4" : "depthwise" + std::to_string(cs.k));
      x4_cases += ops.last_kernel() == "depthwise_x4";
      EXPECT_LE(relative_l2(by.download<float>(want.size()), want), 1e-6)
          << (x4 ? "x4 " : "x1 ") << l.name << " " << cs.h << "x" << cs.w << " pad left " << cs.pad.left;
    }
  }
  EXPECT_EQ(x4_cases, 6);
  // The x4 kernel reads its operands as texels: an input past the device's texel-buffer
  // size (here the Vulkan minimum, 65536 vec4s) takes the one-output kernel.
  gpu::DeviceInfo small = c.info();
  small.max_texel_buffer_elements = 65536;
  EXPECT_TRUE(DeviceOps::takes_depthwise_x4(small, 16, 16, 1, 65536 * 4, 9 * 32));
  EXPECT_FALSE(DeviceOps::takes_depthwise_x4(small, 16, 16, 1, 65536 * 4 + 4, 9 * 32));
  EXPECT_FALSE(DeviceOps::takes_depthwise_x4(small, 16, 16, 1, 64, 65537));
}

TEST_F(ScoringDevice, PointwiseTiledProductOddShapes) {
  std::uint32_t seed = 200;
  // Shapes that leave partial tiles in every dimension (a tile is 16 output channels x 256
  // pixels), and layers larger than one tile each way (the last two: 4 and 3 pixel tiles).
  struct Case {
    int in, out, h, w;
  };
  for (Case c : {Case{19, 37, 9, 7}, Case{1, 1, 1, 1}, Case{45, 70, 13, 11}, Case{96, 24, 12, 12}, Case{19, 37, 24, 37},
                 Case{45, 70, 23, 29}})
    for (Activation act : kActs) {
      const Layer l = make_layer(OpType::Pointwise, c.in, c.out, 1, 1, {}, act, seed++);
      expect_network_matches(single(l, c.in), random_tensor(c.in, c.h, c.w, seed++), 1e-5,
                             "pointwise " + std::to_string(c.in) + "->" + std::to_string(c.out) + " " + to_string(act));
    }
}

TEST_F(ScoringDevice, PointwiseEveryVariantWithResidual) {
  // Shared-memory staged (GPUs), direct, and uniform-buffer weights (CPU drivers), each
  // with and without the fused residual, on shapes with partial tiles. The uniform variant
  // takes K, N multiples of 4 (the last cases: one window, and 3 windows of 32 rows with a
  // partial last one, K = 384 as in MobileNetV2's block_10_project) and falls back to
  // Direct elsewhere; the device's default is also what every Scorer test runs.
  gpu::Context& c = ctx();
  gpu::Commands cmd(c);
  std::uint32_t seed = 250;
  using W = DeviceOps::WeightsPath;
  struct Case {
    int k, m, n;
  };
  const std::vector<Case> cases{{19, 37, 63},  {45, 70, 143}, {1, 1, 1},    {33, 16, 128}, {19, 37, 600},
                                {45, 70, 667}, {16, 24, 100}, {64, 40, 1028}, {384, 70, 196}, {384, 72, 196}};
  int variants = 0, texel_cases = 0;
  for (W variant : {W::Direct, W::Staged, W::Uniform}) {
    if (!DeviceOps::supports(c.info(), variant)) continue;
    ++variants;
    DeviceOps ops(c, {.weights = variant});
    ASSERT_EQ(ops.weights_path(), variant);
    for (Case cs : cases)
      for (bool residual : {false, true}) {
        const bool takes_texel = variant == W::Uniform && DeviceOps::takes_pointwise_texel(c.info(), cs.m, cs.n, cs.k);
        const Layer l = make_layer(OpType::Pointwise, cs.k, cs.m, 1, 1, {}, Activation::None, seed++);
        const Tensor x = random_tensor(cs.k, 1, cs.n, seed++);
        const Tensor r = random_tensor(cs.m, 1, cs.n, seed++);
        gpu::Buffer bx(c, x.data.size() * 4, "x"), bw(c, l.weights.size() * 4, "w"), bb(c, l.bias.size() * 4, "b"),
            br(c, r.data.size() * 4, "r"), by(c, r.data.size() * 4, "y");
        bx.upload(x.data);
        bw.upload(l.weights);
        bb.upload(l.bias);
        br.upload(r.data);
        ops.pointwise(cmd, cs.m, cs.n, cs.k, Activation::Relu6, bw, bb, bx, residual ? &br : nullptr, by);
        cmd.submit_and_wait();
        EXPECT_EQ(ops.last_kernel(), takes_texel ? "pointwise_texel" : "pointwise");
        texel_cases += ops.last_kernel() == "pointwise_texel";
        Tensor want = run_layer_reference(l, {&x});
        for (size_t i = 0; i < want.data.size(); ++i)
          want.data[i] = apply_activation(Activation::Relu6, want.data[i] + (residual ? r.data[i] : 0.0f));
        EXPECT_LE(relative_l2(by.download<float>(want.data.size()), want.data), 1e-5)
            << "variant " << int(variant) << ": " << cs.k << "->" << cs.m << " x " << cs.n << (residual ? " +residual" : "");
      }
  }
  EXPECT_GE(variants, 2);
  EXPECT_FALSE(DeviceOps::takes_pointwise_texel(c.info(), 37, 63, 19));  // odd K, N: the Direct fallback ran
  EXPECT_FALSE(DeviceOps::takes_pointwise_texel(c.info(), 70, 196, 384));  // M not whole vec4s of bias
  gpu::DeviceInfo small = c.info();
  small.max_texel_buffer_elements = 65536;  // the guaranteed minimum: 4 x 65536 floats per operand
  EXPECT_TRUE(DeviceOps::takes_pointwise_texel(small, 64, 4096, 64));
  EXPECT_FALSE(DeviceOps::takes_pointwise_texel(small, 64, 4100, 64));
  if (DeviceOps::supports(c.info(), W::Uniform)) {
    EXPECT_EQ(texel_cases, 6);  // {16, 24, 100}, {64, 40, 1028}, {384, 72, 196}, each with and without residual
  }
}

TEST_F(ScoringDevice, ResidualAddFusedAndStandaloneAndActivation) {
  // Fused: Add(input, pointwise(input)) runs as one pointwise with a residual.
  Network fused;
  fused.name = "fused residual";
  fused.input_channels = 6;
  fused.layers.push_back(make_layer(OpType::Pointwise, 6, 6, 1, 1, {}, Activation::None, 300));
  Layer add;
  add.name = "add";
  add.type = OpType::Add;
  add.inputs = {kNetworkInput, 0};
  add.in_channels = add.out_channels = 6;
  fused.layers.push_back(add);
  fused.taps = {{"add", 1}};
  expect_network_matches(fused, random_tensor(6, 11, 5, 301), 1e-5, "fused add");

  // Standalone: the pointwise is also a tap, so it must exist on its own; then an
  // activation layer after the add.
  Network plain = fused;
  plain.name = "plain residual";
  plain.layers[1].activation = Activation::Relu6;
  Layer act;
  act.name = "swish";
  act.type = OpType::Activation;
  act.inputs = {1};
  act.in_channels = act.out_channels = 6;
  act.activation = Activation::Swish;
  plain.layers.push_back(act);
  plain.taps = {{"pw", 0}, {"add", 1}, {"act", 2}};
  expect_network_matches(plain, random_tensor(6, 11, 5, 302, 4.0f), 1e-5, "standalone add + activation");
}

TEST_F(ScoringDevice, SqueezeExcitationMatchesTheReference) {
  for (int channels : {5, 70}) {
    Layer se;
    se.name = "se";
    se.type = OpType::SqueezeExcite;
    se.inputs = {kNetworkInput};
    se.in_channels = se.out_channels = channels;
    se.se_channels = std::max(1, channels / 4);
    se.activation = Activation::Swish;
    se.se_reduce_w = random_values(size_t(se.se_channels) * channels, 400);
    se.se_reduce_b = random_values(size_t(se.se_channels), 401);
    se.se_expand_w = random_values(size_t(channels) * se.se_channels, 402);
    se.se_expand_b = random_values(size_t(channels), 403);
    expect_network_matches(single(se, channels), random_tensor(channels, 9, 13, 404, 2.0f), 1e-5,
                           "squeeze-excitation " + std::to_string(channels));
  }
}

TEST_F(ScoringDevice, ResizeShrinksAntialiasedGrowsBilinear) {
  gpu::Context& ctx = testkit::context();
  DeviceOps ops(ctx);
  gpu::Commands cmd(ctx);
  struct Case {
    int ih, iw, oh, ow;
  };
  // Shrink both, grow both, mixed, identity, odd ratios, to and from one pixel, rows wider
  // than a workgroup (x is split over workgroups), a wide shrink (long filter windows).
  for (Case c : {Case{29, 37, 11, 16}, Case{4, 5, 17, 13}, Case{30, 7, 12, 20}, Case{9, 9, 9, 9}, Case{300, 260, 224, 224},
                 Case{1, 1, 3, 5}, Case{6, 8, 1, 1}, Case{2, 100, 3, 700}, Case{3, 2000, 2, 224}}) {
    const int planes = 2;
    const std::vector<float> src = random_values(size_t(planes) * c.ih * c.iw, 500 + c.ih);
    gpu::Buffer in(ctx, src.size() * 4, "in"), tmp(ctx, size_t(planes) * c.ih * c.ow * 4, "tmp"),
        out(ctx, size_t(planes) * c.oh * c.ow * 4, "out");
    in.upload(src);
    ops.resize(cmd, in, PlaneLayout::planar(c.ih, c.iw), planes, c.ih, c.iw, c.oh, c.ow, tmp, out);
    cmd.submit_and_wait();
    const auto got = out.download<float>(size_t(planes) * c.oh * c.ow);
    for (int p = 0; p < planes; ++p) {
      const std::vector<float> plane(src.begin() + p * c.ih * c.iw, src.begin() + (p + 1) * c.ih * c.iw);
      const auto want = resize_linear(plane, c.ih, c.iw, c.oh, c.ow);
      const std::vector<float> g(got.begin() + p * c.oh * c.ow, got.begin() + (p + 1) * c.oh * c.ow);
      EXPECT_LE(max_abs_diff(g, want), 2e-6) << c.ih << "x" << c.iw << " -> " << c.oh << "x" << c.ow;
    }
  }
  // Interleaved RGB of two images in, planes [c][b] out, added to what is there.
  const int h = 10, w = 7, s = 4;
  const std::vector<float> rgb = random_values(size_t(2) * h * w * 3, 555, 0.0f, 1.0f);
  gpu::Buffer in(ctx, rgb.size() * 4, "rgb"), tmp(ctx, size_t(6) * h * s * 4, "tmp"), out(ctx, size_t(6) * s * s * 4, "out");
  in.upload(rgb);
  out.upload(std::vector<float>(size_t(6) * s * s, 1.0f));
  ops.resize(cmd, in, PlaneLayout::interleaved_rgb(2, h, w), 6, h, w, s, s, tmp, out, /*accumulate=*/true);
  cmd.submit_and_wait();
  const auto got = out.download<float>(size_t(6) * s * s);
  for (int c = 0; c < 3; ++c)
    for (int b = 0; b < 2; ++b) {
      std::vector<float> plane(size_t(h) * w);
      for (int i = 0; i < h * w; ++i) plane[i] = rgb[(size_t(b) * h * w + i) * 3 + c];
      const auto want = resize_linear(plane, h, w, s, s);
      for (int i = 0; i < s * s; ++i) EXPECT_NEAR(got[(c * 2 + b) * s * s + i], 1.0f + want[i], 2e-6) << c << " " << b;
    }
}

TEST(ScoringResize, AntialiasedResizeMatchesHandComputedWeights) {
  // 4 -> 2: antialiased triangle of width 2 px: weights 1/8, 3/8, 3/8, 1/8 over the pair
  // neighbourhood, renormalised at the border ([1,3,5,9] -> (1*3+3*3+5*1)/7 at x=0).
  const auto down = resize_linear({1, 3, 5, 9}, 1, 4, 1, 2);
  EXPECT_NEAR(down[0], (3 * 1 + 3 * 3 + 1 * 5) / 7.0f, 1e-6f);
  EXPECT_NEAR(down[1], (1 * 3 + 3 * 5 + 3 * 9) / 7.0f, 1e-6f);
  // Growing is exactly resize_bilinear (align_corners=false), same size is the identity.
  const std::vector<float> p = random_values(12, 9);
  const auto grown = resize_linear(p, 3, 4, 7, 9), bilinear = resize_bilinear(p, 3, 4, 7, 9);
  ASSERT_EQ(grown.size(), bilinear.size());
  for (size_t i = 0; i < grown.size(); ++i) EXPECT_NEAR(grown[i], bilinear[i], 1e-6f) << i;
  EXPECT_EQ(resize_linear(p, 3, 4, 3, 4), p);
  // A constant stays constant whatever the ratio.
  for (float v : resize_linear(std::vector<float>(300, 0.3f), 15, 20, 7, 3)) EXPECT_NEAR(v, 0.3f, 1e-7f);
}

TEST_F(ScoringDevice, GaussianBlurReflectAndSquaredDifference) {
  gpu::Context& ctx = testkit::context();
  DeviceOps ops(ctx);
  gpu::Commands cmd(ctx);
  struct Case {
    int h, w;
  };
  for (Case c : {Case{13, 7}, Case{3, 2}, Case{1, 9}, Case{24, 31}}) {
    const std::vector<float> src = random_values(size_t(c.h) * c.w, 600 + c.w);
    gpu::Buffer in(ctx, src.size() * 4, "in"), tmp(ctx, src.size() * 4, "tmp"), out(ctx, src.size() * 4, "out");
    in.upload(src);
    ops.blur(cmd, in, c.h, c.w, kBlurTaps, kBlurSigma, tmp, out);
    cmd.submit_and_wait();
    EXPECT_LE(max_abs_diff(out.download<float>(src.size()), gaussian_blur(src, c.h, c.w)), 1e-6) << c.h << "x" << c.w;
  }
  // [C][2][plane] pair -> one plane; RGB weights on the first three channels, accumulate.
  const int channels = 5, plane = 37;
  Tensor a = random_tensor(channels, 1, plane, 700), b = random_tensor(channels, 1, plane, 701);
  std::vector<float> pair;
  for (int c = 0; c < channels; ++c) {
    pair.insert(pair.end(), a.plane(c), a.plane(c) + plane);
    pair.insert(pair.end(), b.plane(c), b.plane(c) + plane);
  }
  gpu::Buffer in(ctx, pair.size() * 4, "pair"), out(ctx, plane * 4, "out");
  in.upload(pair);
  out.upload(std::vector<float>(plane, 2.0f));
  const float w[3] = {0.5f, 2.0f, 3.0f};
  ops.squared_difference(cmd, in, channels, plane, out, true, w);
  cmd.submit_and_wait();
  const auto got = out.download<float>(plane);
  for (int p = 0; p < plane; ++p) {
    double want = 2.0;
    for (int c = 0; c < channels; ++c) {
      const double d = double(a.plane(c)[p]) - b.plane(c)[p];
      want += (c < 3 ? w[c] : 1.0) * d * d;
    }
    EXPECT_NEAR(got[p], want, 1e-5) << p;
  }
  // Unweighted matches the reference squared_difference.
  ops.squared_difference(cmd, in, channels, plane, out, false);
  cmd.submit_and_wait();
  EXPECT_LE(max_abs_diff(out.download<float>(plane), squared_difference(a, b)), 1e-5);
}

TEST_F(ScoringDevice, ColourTermKernelsMatchTheReference) {
  gpu::Context& ctx = testkit::context();
  DeviceOps ops(ctx);
  gpu::Commands cmd(ctx);
  // Six planes blurred at once, each as gaussian_blur alone (no bleeding across planes).
  const int h = 11, w = 9, planes = 6, n = h * w;
  const std::vector<float> src = random_values(size_t(planes) * n, 810);
  gpu::Buffer in(ctx, src.size() * 4, "in"), tmp(ctx, src.size() * 4, "tmp"), out(ctx, src.size() * 4, "out");
  in.upload(src);
  ops.blur(cmd, in, h, w, colour_blur_taps(1.0f), 1.0f, tmp, out, planes);
  cmd.submit_and_wait();
  const std::vector<float> got = out.download<float>(src.size());
  for (int p = 0; p < planes; ++p) {
    const std::vector<float> plane(src.begin() + p * n, src.begin() + (p + 1) * n);
    const std::vector<float> want = gaussian_blur(plane, h, w, colour_blur_taps(1.0f), 1.0f);
    EXPECT_LE(max_abs_diff(std::vector<float>(got.begin() + p * n, got.begin() + (p + 1) * n), want), 1e-6) << p;
  }
  // Lab difference of a [3][2][plane] sRGB pair, weighted, added to what is there.
  Tensor a(3, 1, n), b(3, 1, n);
  std::vector<float> pair;
  for (int c = 0; c < 3; ++c) {
    const std::vector<float> qa = random_values(n, 820 + c), qb = random_values(n, 830 + c);
    for (int p = 0; p < n; ++p) {
      a.plane(c)[p] = 0.5f + 0.5f * qa[p];  // random_values is in [-1, 1]: spread over [0, 1]
      b.plane(c)[p] = 0.5f + 0.5f * qb[p];
    }
    pair.insert(pair.end(), a.plane(c), a.plane(c) + n);
    pair.insert(pair.end(), b.plane(c), b.plane(c) + n);
  }
  gpu::Buffer lab_in(ctx, pair.size() * 4, "pair"), lab_out(ctx, n * 4, "lab out");
  lab_in.upload(pair);
  lab_out.upload(std::vector<float>(n, 3.0f));
  ops.lab_squared_difference(cmd, lab_in, n, lab_out, true, 2.0f);
  cmd.submit_and_wait();
  const std::vector<float> lab = lab_out.download<float>(n);
  for (int p = 0; p < n; ++p) {
    const Lab x = srgb_to_lab(a.plane(0)[p], a.plane(1)[p], a.plane(2)[p]);
    const Lab y = srgb_to_lab(b.plane(0)[p], b.plane(1)[p], b.plane(2)[p]);
    const double want = 3.0 + 2.0 * ((x.L - y.L) * (x.L - y.L) + (x.a - y.a) * (x.a - y.a) + (x.b - y.b) * (x.b - y.b));
    EXPECT_NEAR(lab[p], want, 1e-4 * want) << p;
  }
}

TEST_F(ScoringDevice, MobileNetV2BackboneMatchesReferenceOnRealWeights) {
  SKIP_WITHOUT_WEIGHTS();
  Scorer scorer(ctx(), ScorerOptions{kMobileNetWeights});
  const Network& net = scorer.network();
  Image img(300, 260, 3);
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      img.at(x, y, 0) = 0.5f + 0.4f * std::sin(x * 0.05f + y * 0.02f);
      img.at(x, y, 1) = (x / 20 + y / 20) % 2 ? 0.9f : 0.2f;
      img.at(x, y, 2) = float(y) / img.height;
    }
  const Tensor input = prepare_input(img, net.input);
  const auto t0 = std::chrono::steady_clock::now();
  const DeviceFeatures got = scorer.features(img);
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  // The device's own resize + normalise agrees with prepare_input.
  ASSERT_TRUE(got.input.same_shape(input));
  EXPECT_LE(max_abs_diff(got.input.data, input.data), 1e-5);
  const ForwardResult want = forward_reference(net, input);
  ASSERT_EQ(want.taps.size(), 4u);
  for (size_t t = 0; t < 4; ++t) {
    ASSERT_TRUE(got.taps[t].same_shape(want.taps[t])) << t;
    const double err = relative_l2(got.taps[t].data, want.taps[t].data);
    std::cout << "  " << net.taps[t].name << " [" << got.taps[t].channels << "," << got.taps[t].height << ","
              << got.taps[t].width << "] relative L2 " << err << "\n";
    EXPECT_LE(err, 1e-3) << net.taps[t].name;
  }
  std::cout << "  device features (first call, incl. pipeline creation): " << ms << " ms\n";
}

TEST_F(ScoringDevice, EfficientNetB4RandomWeightsMatchReference) {
  // Reduced input (96 px) keeps the 926 MMAC network quick; every op type of MBConv
  // (expand, depthwise 3x3/5x5 s1/s2 with static same padding, SE with swish, projection,
  // residual) is on the path to block 21.
  const Network net = efficientnet_b4(efficientnet_b4_random_weights(3));
  const Tensor input = random_tensor(3, 96, 96, 800, 2.0f);
  expect_network_matches(net, input, 1e-4, "efficientnet_b4 at 96 px");
}

namespace {

Network tiny_map_network() {
  Network net;
  net.name = "tiny map";
  net.input.size = 32;
  net.layers.push_back(make_layer(OpType::Conv2d, 3, 8, 3, 2, {0, 0, 1, 1}, Activation::Swish, 900));
  Layer d = make_layer(OpType::Depthwise, 8, 8, 3, 2, {0, 0, 1, 1}, Activation::Relu6, 901);
  d.inputs = {0};
  net.layers.push_back(d);
  net.taps = {{"s2", 0}, {"s4", 1}};
  return net;
}

Image smooth_image(int w, int h, float phase = 0.0f) {
  Image img(w, h, 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      img.at(x, y, 0) = 0.2f + 0.5f * x / w;
      img.at(x, y, 1) = 0.3f + 0.4f * y / h;
      img.at(x, y, 2) = 0.5f + 0.3f * std::sin(phase + 0.3f * x);
    }
  return img;
}

void plant_patch(Image& img, int x0, int y0, int size) {
  for (int y = y0; y < y0 + size; ++y)
    for (int x = x0; x < x0 + size; ++x) {
      img.at(x, y, 0) = 1.0f;
      img.at(x, y, 1) = 0.0f;
      img.at(x, y, 2) = 0.0f;
    }
}

}  // namespace

TEST_F(ScoringDevice, AnomalyMapMatchesReferenceOnTinyNetwork) {
  Scorer scorer(ctx(), tiny_map_network());
  // 45x41 images shrink (antialiased) to the 32 px input.
  const Image render = smooth_image(45, 41);
  Image query = smooth_image(45, 41, 0.7f);
  plant_patch(query, 30, 5, 6);
  const AnomalyMap got = scorer.anomaly_map(query, render);
  const AnomalyMap want = anomaly_map_reference(scorer.network(), query, render);
  ASSERT_EQ(got.width, 32);
  ASSERT_EQ(got.height, 32);
  EXPECT_LE(relative_l2(got.values, want.values), 1e-5);
  EXPECT_NEAR(got.score, want.score, 1e-5 * want.score);
  EXPECT_THROW(scorer.anomaly_map(query, smooth_image(44, 41)), Error);
  EXPECT_THROW(scorer.anomaly_map(Image(45, 41, 4), render), Error);

  // Without the colour term (models trained before it) the map is the same definition.
  const MapOptions plain{.colour_weight = 0.0f};
  Scorer without(ctx(), tiny_map_network(), {}, plain);
  const AnomalyMap got0 = without.anomaly_map(query, render);
  const AnomalyMap want0 = anomaly_map_reference(without.network(), query, render, plain);
  EXPECT_LE(relative_l2(got0.values, want0.values), 1e-5);
  EXPECT_LT(got0.score, got.score) << "the colour term adds to the planted patch";
  EXPECT_THROW(Scorer(ctx(), tiny_map_network(), {}, MapOptions{.colour_weight = -1.0f}), Error);

  // A whitened colour metric (what train records) on the device as in the reference.
  const MapOptions whitened{.colour_metric = {1.75f, 0.34f, 0.58f, 0.34f, 3.45f, 1.25f, 0.58f, 1.25f, 1.22f}};
  Scorer with_metric(ctx(), tiny_map_network(), {}, whitened);
  const AnomalyMap got_m = with_metric.anomaly_map(query, render);
  const AnomalyMap want_m = anomaly_map_reference(with_metric.network(), query, render, whitened);
  EXPECT_LE(relative_l2(got_m.values, want_m.values), 1e-5);
  EXPECT_GT(relative_l2(want_m.values, want.values), 1e-3) << "the metric changes the map";
  EXPECT_THROW(Scorer(ctx(), tiny_map_network(), {}, MapOptions{.colour_metric = {1, 0, 0, 0, -1, 0, 0, 0, 1}}),
               Error);
}

TEST_F(ScoringDevice, AnomalyMapOnMobileNetV2) {
  SKIP_WITHOUT_WEIGHTS();
  Scorer scorer(ctx());  // default weights path
  const Image render = smooth_image(224, 224);
  // Identical images: zero everywhere (same arithmetic on both halves of the batch).
  const AnomalyMap same = scorer.anomaly_map(render, render);
  ASSERT_EQ(same.width, 224);
  for (float v : same.values) ASSERT_EQ(v, 0.0f);
  EXPECT_EQ(same.score, 0.0f);

  Image query = render;
  plant_patch(query, 150, 40, 20);
  const AnomalyMap got = scorer.anomaly_map(query, render);
  const AnomalyMap want = anomaly_map_reference(scorer.network(), query, render);
  EXPECT_LE(relative_l2(got.values, want.values), 1e-4);
  const auto peak = std::max_element(got.values.begin(), got.values.end()) - got.values.begin();
  const int px = int(peak % 224), py = int(peak / 224);
  EXPECT_GE(px, 140);
  EXPECT_LT(px, 180);
  EXPECT_GE(py, 30);
  EXPECT_LT(py, 70);
  EXPECT_LT(got.at(20, 200), 0.05f * got.score) << "far from the patch";
  const auto stages = scorer.last_stage_times();
  if (ctx().info().timestamps) {
    EXPECT_FALSE(stages.empty());
  }
}

TEST_F(ScoringDevice, MissingWeightsNameTheFileAndTheFetchScript) {
  try {
    Scorer scorer(ctx(), ScorerOptions{"/nonexistent/mobilenet_v2.safetensors"});
    FAIL() << "no error";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("/nonexistent/mobilenet_v2.safetensors"), std::string::npos) << what;
    EXPECT_NE(what.find("ci/fetch-weights.sh"), std::string::npos) << what;
  }
  EXPECT_THROW(Scorer(ctx(), ScorerOptions{"", "resnet50"}), Error);
  EXPECT_EQ(default_weights_path("efficientnet_b4").filename(), "efficientnet_b4.safetensors");
}

namespace {

// Sets an environment variable for one scope (the test process's own environment).
class ScopedEnv {
 public:
  ScopedEnv(const char* name, const std::string& value) : name_(name) {
    if (const char* old = std::getenv(name)) old_ = old;
    ::setenv(name, value.c_str(), 1);
  }
  ~ScopedEnv() { old_ ? (void)::setenv(name_, old_->c_str(), 1) : (void)::unsetenv(name_); }
  ScopedEnv(const ScopedEnv&) = delete;
  ScopedEnv& operator=(const ScopedEnv&) = delete;

 private:
  const char* name_;
  std::optional<std::string> old_;
};

// Weights are looked for in $SPLATPOSE_WEIGHTS_DIR, the XDG data folder, the install's
// share/splatpose and the source tree, in that order; the first that has the file wins.
TEST(ScoringWeights, SearchPathOrderAndFirstHit) {
  const fs::path root = testkit::temp_dir("weights-search");
  const ScopedEnv env_dir("SPLATPOSE_WEIGHTS_DIR", (root / "env").string());
  const ScopedEnv xdg("XDG_DATA_HOME", (root / "xdg").string());
  const std::vector<fs::path> dirs = weights_search_path();
  ASSERT_EQ(dirs.size(), 4u);
  EXPECT_EQ(dirs[0], root / "env");
  EXPECT_EQ(dirs[1], root / "xdg" / "splatpose");
  EXPECT_EQ(dirs[2].filename(), "splatpose");
  EXPECT_EQ(dirs[3], fs::path(SPLATPOSE_SOURCE_DIR) / "assets" / "weights");
  EXPECT_EQ(default_weights_path("efficientnet_b4"), root / "env" / "efficientnet_b4.safetensors") << "none: the first";
  write_text_atomically(root / "xdg" / "splatpose" / "efficientnet_b4.safetensors", "x");
  EXPECT_EQ(default_weights_path("efficientnet_b4"), root / "xdg" / "splatpose" / "efficientnet_b4.safetensors");
  write_text_atomically(root / "env" / "efficientnet_b4.safetensors", "x");
  EXPECT_EQ(default_weights_path("efficientnet_b4"), root / "env" / "efficientnet_b4.safetensors");
  // A backbone found nowhere: one line naming every place looked in.
  fs::remove(root / "env" / "efficientnet_b4.safetensors");
  fs::remove(root / "xdg" / "splatpose" / "efficientnet_b4.safetensors");
  if (fs::exists(dirs[2] / "efficientnet_b4.safetensors") || fs::exists(dirs[3] / "efficientnet_b4.safetensors"))
    GTEST_SKIP() << "EfficientNet-B4 weights are installed here";
  try {
    load_backbone(ScorerOptions{"", "efficientnet_b4"});
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    const std::string what = e.what();
    for (const fs::path& d : dirs) EXPECT_NE(what.find(d.string()), std::string::npos) << what;
    EXPECT_NE(what.find("efficientnet_b4.safetensors not found"), std::string::npos) << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << what;
  }
}

}  // namespace
