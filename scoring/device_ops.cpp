#include "scoring/device_ops.hpp"

#include <shaders/spirv.hpp>

#include <algorithm>

#include "engine/core/error.hpp"
#include "scoring/anomaly_map.hpp"

namespace splatpose::scoring {

namespace {

// Push-constant blocks, laid out as the shaders declare them (4-byte scalars only).
struct ConvPush {
  std::uint32_t in_c, in_h, in_w, batch, out_h, out_w, stride, act;
  std::int32_t pad_top, pad_left;
  std::uint32_t out_c;
};
struct PointwisePush {
  std::uint32_t m, n, k, act, has_residual, tiles_n;
};
struct SeMeanPush {
  std::uint32_t planes, hw;
};
struct SeGatePush {
  std::uint32_t channels, se, batch, act;
};
struct ScalePush {
  std::uint32_t hw, count;
};
struct EltwisePush {
  std::uint32_t count, add, act;
};
struct NormalizePush {
  float mean[3], inv_std[3];
  std::uint32_t plane_size, batch, count;
};
struct SqdiffPush {
  float weight[3];
  std::uint32_t channels, plane_size, accumulate;
};
struct ResizePush {
  std::uint32_t in_h, in_w, out_len, axis, div, s_q, s_r, sy, sx, accumulate;
};
constexpr int kMaxBlurTaps = 15;
struct BlurPush {
  std::uint32_t w, h, axis, radius, planes;
  float k[kMaxBlurTaps];
};
struct LabSqdiffPush {
  float m[3][4];  // rows of weight * metric, xyz used
  std::uint32_t plane_size, accumulate;
};

constexpr std::uint32_t kPointwiseTm = 16, kPointwiseTn = 64 * 4;  // pointwise{,_texel}.comp: TM channels x 256 pixels
// conv2d_uniform.comp's weight window.
constexpr std::size_t kUniformWindowBytes = 64 * 1024, kUniformWindowFloats = kUniformWindowBytes / 4;
constexpr std::uint32_t kConvWg = 64, kConvChannels = 8;  // conv2d.comp: OCB
constexpr std::uint32_t kConvUniformChannels = 16;       // conv2d_uniform.comp: OCB

std::uint32_t act_code(Activation a) {
  switch (a) {
    case Activation::None: return 0;
    case Activation::Relu6: return 1;
    case Activation::Swish: return 2;
  }
  return 0;
}

std::uint32_t u32(std::size_t v) {
  if (v > 0xffffffffull) throw Error("scorer: tensor too large for 32-bit indexing");
  return std::uint32_t(v);
}

}  // namespace

std::vector<float> pack_squeeze_excite(const Layer& l) {
  std::vector<float> p;
  p.reserve(l.se_reduce_w.size() + l.se_reduce_b.size() + l.se_expand_w.size() + l.se_expand_b.size());
  for (const auto* v : {&l.se_reduce_w, &l.se_reduce_b, &l.se_expand_w, &l.se_expand_b}) p.insert(p.end(), v->begin(), v->end());
  return p;
}

bool DeviceOps::supports(const gpu::DeviceInfo& info, WeightsPath path) {
  return path != WeightsPath::Uniform || info.max_uniform_buffer_range >= kUniformWindowBytes;
}

bool DeviceOps::conv_takes_uniform_weights(const Layer& l) {
  return l.type == OpType::Conv2d &&
         std::size_t(l.out_channels) * l.in_channels * l.kernel * l.kernel <= kUniformWindowFloats;
}

bool DeviceOps::takes_depthwise_x4(const gpu::DeviceInfo& info, int in_w, int out_w, int pad_left,
                                   std::size_t in_floats, std::size_t weight_floats) {
  return in_w > 0 && out_w > 0 && in_w % 4 == 0 && out_w % 4 == 0 && pad_left >= 0 &&
         info.fits_texel_view(in_floats / 4) && info.fits_texel_view(weight_floats);
}

bool DeviceOps::takes_pointwise_texel(const gpu::DeviceInfo& info, int m, int n, int k) {
  if (m <= 0 || n <= 0 || k <= 0 || m % 4 || n % 4 || k % 4) return false;
  const std::size_t most = std::max({std::size_t(m) * k, std::size_t(k) * n, std::size_t(m) * n}) / 4;
  return info.fits_texel_view(most);
}

static DeviceOps::WeightsPath default_weights_path(const gpu::DeviceInfo& info) {
  using W = DeviceOps::WeightsPath;
  if (info.type != gpu::DeviceType::cpu) return W::Staged;
  return DeviceOps::supports(info, W::Uniform) ? W::Uniform : W::Direct;
}

DeviceOps::DeviceOps(const gpu::Context& ctx, Choice choice)
    : ctx_(&ctx),
      wg_(std::min<std::uint32_t>(256, std::max<std::uint32_t>(ctx.info().max_workgroup_invocations, 64))),
      weights_(choice.weights.value_or(default_weights_path(ctx.info()))),
      depthwise_x4_(choice.depthwise_x4.value_or(ctx.info().prefers_texel_reads())),
      kernels_(ctx) {
  if (!supports(ctx.info(), weights_)) throw Error(ctx.info().name + ": uniform-buffer weights not supported");
}

const gpu::Kernel& DeviceOps::kernel(gpu::KernelDesc desc) {
  last_kernel_ = desc.name;
  return kernels_.get(std::move(desc));
}

gpu::Groups DeviceOps::groups(std::uint64_t items, std::uint32_t wg) const {
  return gpu::groups_1d(gpu::ceil_div(items, wg), ctx_->info());
}

void DeviceOps::conv(gpu::Commands& cmd, const Layer& l, const gpu::Buffer& weights, const gpu::Buffer& bias,
                     const gpu::Buffer& in, Shape in_shape, int batch, const gpu::Buffer& out) {
  using enum gpu::BindingKind;
  const bool dw = l.type == OpType::Depthwise;
  if (!dw && l.type != OpType::Conv2d) throw Error("layer '" + l.name + "': not a convolution");
  const int oh = conv_output_size(in_shape.height, l.kernel, l.stride, l.pad.top, l.pad.bottom);
  const int ow = conv_output_size(in_shape.width, l.kernel, l.stride, l.pad.left, l.pad.right);
  ConvPush p{u32(in_shape.channels), u32(in_shape.height), u32(in_shape.width), u32(batch), u32(oh), u32(ow),
             u32(l.stride),           act_code(l.activation), l.pad.top,        l.pad.left,  u32(l.out_channels)};
  // Dense: the weights through a uniform buffer on CPU drivers when they fit one block.
  const bool uniform_weights = weights_ == WeightsPath::Uniform && conv_takes_uniform_weights(l);
  // x: pixel blocks; y: planes (depthwise) or image x block of output channels (dense).
  const std::uint64_t pixel_groups = gpu::ceil_div(std::uint64_t(oh) * ow, kConvWg);
  const std::uint64_t y =
      dw ? std::uint64_t(l.out_channels) * batch
         : std::uint64_t(batch) * gpu::ceil_div(l.out_channels, uniform_weights ? kConvUniformChannels : kConvChannels);
  const gpu::DeviceInfo& info = ctx_->info();
  if (pixel_groups > info.max_workgroup_count[0] || y > info.max_workgroup_count[1])
    throw Error("layer '" + l.name + "': feature map too large for one dispatch");
  if (dw && l.kernel != 3 && l.kernel != 5)
    throw Error("layer '" + l.name + "': depthwise kernels are 3x3 or 5x5, not " + std::to_string(l.kernel));
  const std::size_t in_floats = std::size_t(in_shape.channels) * batch * in_shape.height * in_shape.width;
  const std::size_t weight_floats = std::size_t(l.out_channels) * l.kernel * l.kernel;
  if (dw && depthwise_x4_ && takes_depthwise_x4(info, in_shape.width, ow, l.pad.left, in_floats, weight_floats)) {
    const std::uint64_t quad_groups = gpu::ceil_div(std::uint64_t(oh) * ow / 4, kConvWg);
    // Texel reads of all three operands (vec4 input; float weights and bias).
    const gpu::Kernel& k4 = kernel({.name = "depthwise_x4",
                                    .spirv = spirv::scoring_depthwise_x4,
                                    .bindings = {texel_vec4, texel_float, texel_float, storage},
                                    .push_bytes = sizeof(ConvPush),
                                    .spec = {kConvWg, u32(l.kernel), u32(l.stride), u32(l.pad.left)}});
    if (oh > 0 && in_floats > 0)
      cmd.dispatch(k4,
                   {gpu::Binding(in, 0, in_floats * 4), gpu::Binding(weights, 0, weight_floats * 4),
                    gpu::Binding(bias, 0, std::size_t(l.out_channels) * 4), &out},
                   p, gpu::Groups{u32(quad_groups), u32(y), 1});
    return;
  }
  if (uniform_weights) {
    const gpu::Kernel& ku = kernel({.name = "conv2d_uniform",
                                    .spirv = spirv::scoring_conv2d_uniform,
                                    .bindings = {storage, uniform, storage, storage},
                                    .push_bytes = sizeof(ConvPush),
                                    .spec = {kConvWg, u32(l.kernel)}});
    const std::size_t range = std::min(kUniformWindowBytes, weights.size());
    if (oh > 0 && ow > 0)
      cmd.dispatch(ku, {&in, gpu::Binding(weights, 0, range), &bias, &out}, p, gpu::Groups{u32(pixel_groups), u32(y), 1});
    return;
  }
  const gpu::Kernel& k =
      !dw ? kernel({.name = "conv2d",
                    .spirv = spirv::scoring_conv2d,
                    .bindings = gpu::storage_buffers(4),
                    .push_bytes = sizeof(ConvPush),
                    .spec = {kConvWg, u32(l.kernel)}})
          : kernel({.name = "depthwise" + std::to_string(l.kernel),
                    .spirv = spirv::scoring_depthwise({.kernel_size = u32(l.kernel)}),
                    .bindings = gpu::storage_buffers(4),
                    .push_bytes = sizeof(ConvPush),
                    .spec = {kConvWg}});
  if (oh > 0 && ow > 0) cmd.dispatch(k, {&in, &weights, &bias, &out}, p, gpu::Groups{u32(pixel_groups), u32(y), 1});
}

void DeviceOps::pointwise(gpu::Commands& cmd, int m, int n, int k, Activation act, const gpu::Buffer& weights,
                          const gpu::Buffer& bias, const gpu::Buffer& in, const gpu::Buffer* residual,
                          const gpu::Buffer& out) {
  using enum gpu::BindingKind;
  const std::uint32_t tiles_n = u32(gpu::ceil_div(n, kPointwiseTn));
  // Without a residual the binding is never read; the input stands in for it.
  const gpu::Buffer& res = residual ? *residual : in;
  const std::uint32_t tiles_m = u32(gpu::ceil_div(m, kPointwiseTm));
  PointwisePush p{u32(m), u32(n), u32(k), act_code(act), residual ? 1u : 0u, tiles_n};
  const gpu::Groups groups = gpu::groups_1d(std::uint64_t(tiles_m) * tiles_n, ctx_->info());
  if (weights_ == WeightsPath::Uniform && takes_pointwise_texel(ctx_->info(), m, n, k)) {
    // Each operand viewed as exactly its vec4s (the buffers may be larger scratch).
    const auto view = [](const gpu::Buffer& b, std::size_t floats) { return gpu::Binding(b, 0, floats * sizeof(float)); };
    const std::size_t mk = std::size_t(m) * k, kn = std::size_t(k) * n, mn = std::size_t(m) * n;
    if (weights.size() < mk * 4 || bias.size() < std::size_t(m) * 4 || in.size() < kn * 4 || (residual && res.size() < mn * 4))
      throw Error("pointwise: an operand buffer is smaller than its shape");
    cmd.dispatch(kernel({.name = "pointwise_texel",
                         .spirv = spirv::scoring_pointwise_texel,
                         .bindings = {texel_vec4, texel_vec4, texel_vec4, texel_vec4, storage},
                         .push_bytes = sizeof(PointwisePush)}),
                 {view(in, kn), view(weights, mk), view(bias, m), view(res, residual ? mn : 4), &out}, p, groups);
    return;
  }
  const WeightsPath v = weights_ == WeightsPath::Staged ? WeightsPath::Staged : WeightsPath::Direct;
  cmd.dispatch(kernel({.name = "pointwise", .spirv = spirv::scoring_pointwise, .bindings = gpu::storage_buffers(5), .push_bytes = sizeof(PointwisePush), .spec = {std::uint32_t(v)}}),
               {&in, &weights, &bias, &res, &out}, p, groups);
}

void DeviceOps::squeeze_excite(gpu::Commands& cmd, const Layer& l, const gpu::Buffer& packed, const gpu::Buffer& in,
                               Shape shape, int batch, const gpu::Buffer& means, const gpu::Buffer& gates,
                               const gpu::Buffer& out) {
  if (l.se_channels > kMaxSqueezeChannels)
    throw Error("layer '" + l.name + "': squeeze-excitation wider than " + std::to_string(kMaxSqueezeChannels));
  const std::uint32_t planes = u32(std::size_t(shape.channels) * batch);
  const std::uint32_t hw = u32(std::size_t(shape.height) * shape.width);
  cmd.dispatch(kernel({.name = "se_mean", .spirv = spirv::scoring_se_mean, .bindings = gpu::storage_buffers(2), .push_bytes = sizeof(SeMeanPush), .spec = {64}}), {&in, &means},
               SeMeanPush{planes, hw}, gpu::groups_1d(planes, ctx_->info()));
  cmd.dispatch(kernel({.name = "se_gate", .spirv = spirv::scoring_se_gate, .bindings = gpu::storage_buffers(3), .push_bytes = sizeof(SeGatePush), .spec = {64, u32(kMaxSqueezeChannels)}}),
               {&means, &packed, &gates},
               SeGatePush{u32(shape.channels), u32(l.se_channels), u32(batch), act_code(l.activation)},
               gpu::Groups{u32(batch), 1, 1});
  const std::size_t count = std::size_t(planes) * hw;
  cmd.dispatch(kernel({.name = "scale_planes", .spirv = spirv::scoring_scale_planes, .bindings = gpu::storage_buffers(3), .push_bytes = sizeof(ScalePush), .spec = {wg_}}), {&in, &gates, &out},
               ScalePush{hw, u32(count)}, groups(count, wg_));
}

void DeviceOps::eltwise(gpu::Commands& cmd, const gpu::Buffer& a, const gpu::Buffer* b, const gpu::Buffer& out,
                        std::size_t count, Activation act) {
  cmd.dispatch(kernel({.name = "eltwise", .spirv = spirv::scoring_eltwise, .bindings = gpu::storage_buffers(3), .push_bytes = sizeof(EltwisePush), .spec = {wg_}}), {&a, b ? b : &a, &out},
               EltwisePush{u32(count), b ? 1u : 0u, act_code(act)}, groups(count, wg_));
}

void DeviceOps::normalize(gpu::Commands& cmd, const gpu::Buffer& in, const gpu::Buffer& out, const InputSpec& spec,
                          int plane_size, int batch) {
  NormalizePush p{};
  for (int c = 0; c < 3; ++c) {
    p.mean[c] = spec.mean[c];
    p.inv_std[c] = 1.0f / spec.std[c];
  }
  p.plane_size = u32(plane_size);
  p.batch = u32(batch);
  p.count = u32(std::size_t(3) * batch * plane_size);
  cmd.dispatch(kernel({.name = "normalize", .spirv = spirv::scoring_normalize, .bindings = gpu::storage_buffers(2), .push_bytes = sizeof(NormalizePush), .spec = {wg_}}), {&in, &out}, p,
               groups(p.count, wg_));
}

void DeviceOps::resize(gpu::Commands& cmd, const gpu::Buffer& in, PlaneLayout layout, int planes, int in_h, int in_w,
                       int out_h, int out_w, const gpu::Buffer& tmp, const gpu::Buffer& out, bool accumulate) {
  if (in_h <= 0 || in_w <= 0 || out_h <= 0 || out_w <= 0 || planes <= 0) throw Error("resize: empty size");
  // Grid (columns / wg, rows, planes): see resize_axis.comp; Commands::dispatch checks it
  // against the device's workgroup-count limits.
  const gpu::Kernel& k = kernel({.name = "resize_axis", .spirv = spirv::scoring_resize_axis, .bindings = gpu::storage_buffers(2), .push_bytes = sizeof(ResizePush), .spec = {wg_}});
  cmd.dispatch(k, {&in, &tmp}, ResizePush{u32(in_h), u32(in_w), u32(out_w), 0, layout.div, layout.s_q, layout.s_r,
                                          layout.sy, layout.sx, 0},
               gpu::Groups{u32(gpu::ceil_div(u32(out_w), wg_)), u32(in_h), u32(planes)});
  const PlaneLayout mid = PlaneLayout::planar(in_h, out_w);
  cmd.dispatch(k, {&tmp, &out}, ResizePush{u32(in_h), u32(out_w), u32(out_h), 1, mid.div, mid.s_q, mid.s_r, mid.sy,
                                           mid.sx, accumulate ? 1u : 0u},
               gpu::Groups{u32(gpu::ceil_div(u32(out_w), wg_)), u32(out_h), u32(planes)});
}

void DeviceOps::squared_difference(gpu::Commands& cmd, const gpu::Buffer& pair, int channels, int plane_size,
                                   const gpu::Buffer& out, bool accumulate, const float* rgb_weight) {
  SqdiffPush p{{1, 1, 1}, u32(channels), u32(plane_size), accumulate ? 1u : 0u};
  if (rgb_weight) std::copy(rgb_weight, rgb_weight + 3, p.weight);
  cmd.dispatch(kernel({.name = "sqdiff", .spirv = spirv::scoring_sqdiff, .bindings = gpu::storage_buffers(2), .push_bytes = sizeof(SqdiffPush), .spec = {wg_}}), {&pair, &out}, p,
               groups(plane_size, wg_));
}

void DeviceOps::lab_squared_difference(gpu::Commands& cmd, const gpu::Buffer& pair, int plane_size,
                                       const gpu::Buffer& out, bool accumulate, float weight,
                                       const ColourMetric& metric) {
  LabSqdiffPush p{{}, u32(plane_size), accumulate ? 1u : 0u};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) p.m[i][j] = weight * metric[3 * i + j];
  cmd.dispatch(kernel({.name = "lab_sqdiff", .spirv = spirv::scoring_lab_sqdiff, .bindings = gpu::storage_buffers(2), .push_bytes = sizeof(LabSqdiffPush), .spec = {wg_}}), {&pair, &out}, p,
               groups(plane_size, wg_));
}

void DeviceOps::blur(gpu::Commands& cmd, const gpu::Buffer& in, int h, int w, int taps, float sigma,
                     const gpu::Buffer& tmp, const gpu::Buffer& out, int planes) {
  if (taps > kMaxBlurTaps) throw Error("blur: at most " + std::to_string(kMaxBlurTaps) + " taps");
  const std::vector<float> kern = gaussian_kernel(taps, sigma);
  BlurPush p{u32(w), u32(h), 0, u32(taps / 2), u32(planes), {}};
  std::copy(kern.begin(), kern.end(), p.k);
  const gpu::Kernel& k = kernel({.name = "blur_axis", .spirv = spirv::scoring_blur_axis, .bindings = gpu::storage_buffers(2), .push_bytes = sizeof(BlurPush), .spec = {wg_}});
  const std::size_t n = std::size_t(w) * h * planes;
  cmd.dispatch(k, {&in, &tmp}, p, groups(n, wg_));
  p.axis = 1;
  cmd.dispatch(k, {&tmp, &out}, p, groups(n, wg_));
}

}  // namespace splatpose::scoring
