#include "scoring/scorer.hpp"

#include <dlfcn.h>

#include <algorithm>
#include <cstdlib>
#include <optional>

#include "engine/core/error.hpp"
#include "scoring/device_ops.hpp"

namespace splatpose::scoring {

namespace fs = std::filesystem;

// PREFIX/share of the binary holding this code: libsplatpose.so when a program links the
// library (dladdr names it), else the executable.
static fs::path install_data_dir() {
  Dl_info info{};
  if (dladdr(reinterpret_cast<void*>(&install_data_dir), &info) != 0 && info.dli_fname) {
    const fs::path so = info.dli_fname;
    if (so.is_absolute() && so.filename().string().find(".so") != std::string::npos)
      return (so.parent_path() / SPLATPOSE_LIB_TO_DATA).lexically_normal();
  }
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  return ec ? fs::path(SPLATPOSE_INSTALL_DATA_DIR) : exe.parent_path().parent_path() / "share";
}

std::vector<fs::path> weights_search_path() {
  std::vector<fs::path> dirs;
  if (const char* dir = std::getenv("SPLATPOSE_WEIGHTS_DIR"); dir && *dir) dirs.emplace_back(dir);
  if (const char* data = std::getenv("XDG_DATA_HOME"); data && *data) dirs.push_back(fs::path(data) / "splatpose");
  else if (const char* home = std::getenv("HOME"); home && *home) dirs.push_back(fs::path(home) / ".local/share/splatpose");
  // PREFIX/share/splatpose beside PREFIX/bin/splatpose or PREFIX/<libdir>/libsplatpose.so,
  // wherever the install or package put it.
  dirs.push_back(install_data_dir() / "splatpose");
  dirs.push_back(fs::path(SPLATPOSE_SCORING_SOURCE_DIR) / "assets" / "weights");
  return dirs;
}

fs::path default_weights_path(const std::string& backbone) {
  const fs::path file = backbone + ".safetensors";
  const std::vector<fs::path> dirs = weights_search_path();
  for (const fs::path& dir : dirs) {
    std::error_code ec;
    if (fs::is_regular_file(dir / file, ec)) return dir / file;
  }
  return dirs.front() / file;
}

std::string pinned_weights_sha256(const std::string& backbone) {
  // nsfwjs 4.3.0's MobileNetV2 through assets/convert/tfjs_to_safetensors.js; ci/fetch-weights.sh
  // checks its output against the same value.
  return backbone == "mobilenet_v2" ? "1a0947a36d4abf1bb2e660b9125b2548d027c7eb415b46b2b7377efdb83fc3cd" : "";
}

Network load_backbone(const ScorerOptions& options) {
  const bool mobilenet = options.backbone == "mobilenet_v2";
  if (!mobilenet && options.backbone != "efficientnet_b4")
    throw Error("unknown backbone '" + options.backbone + "' (mobilenet_v2 or efficientnet_b4)");
  const std::string how = mobilenet ? "fetch them with `bash ci/fetch-weights.sh`, or pass --weights FILE"
                                    : "convert the EfficientNet-B4 checkpoint to safetensors as scoring/README.md "
                                      "describes, or pass --weights FILE";
  std::error_code ec;
  if (options.weights.empty()) {
    const fs::path path = default_weights_path(options.backbone);
    if (!fs::is_regular_file(path, ec)) {
      std::string places;
      for (const fs::path& dir : weights_search_path()) places += (places.empty() ? "" : ", ") + dir.string();
      throw Error("CNN weights " + path.filename().string() + " not found in " + places + "; " + how);
    }
    return mobilenet ? mobilenet_v2_from_safetensors(path) : efficientnet_b4_from_safetensors(path);
  }
  if (!fs::is_regular_file(options.weights, ec)) fail_file(options.weights, "weights not found; " + how);
  return mobilenet ? mobilenet_v2_from_safetensors(options.weights) : efficientnet_b4_from_safetensors(options.weights);
}

struct Scorer::Impl {
  struct DeviceLayer {
    std::optional<gpu::Buffer> weights, bias;
    int fused_pointwise = -1;  // Add: the pointwise projection computed here with the residual
    int residual = 0;          // Add with fused_pointwise: the other input
    bool skipped = false;      // pointwise folded into a later Add
  };

  const gpu::Context* ctx;
  DeviceOps ops;
  gpu::Commands cmd;
  std::vector<DeviceLayer> layers;
  std::vector<gpu::ScratchBuffer> outputs;
  gpu::ScratchBuffer image{*ctx, "scorer image"}, rgb_tmp{*ctx, "scorer resize tmp"}, rgb{*ctx, "scorer rgb 224"},
      input{*ctx, "scorer input"}, means{*ctx, "scorer se means"}, gates{*ctx, "scorer se gates"},
      map_sum{*ctx, "anomaly sum"}, map_tmp{*ctx, "anomaly tmp"}, map{*ctx, "anomaly map"},
      tap_diff{*ctx, "tap difference"}, tap_tmp{*ctx, "tap upsample tmp"}, colour{*ctx, "colour blurred"},
      colour_tmp{*ctx, "colour blur tmp"};
  std::vector<gpu::StageTime> times;

  Impl(const gpu::Context& c, const Network& net, DeviceOps::Choice kernels)
      : ctx(&c), ops(c, kernels), cmd(c, std::uint32_t(net.layers.size() + 64)) {
    layers.resize(net.layers.size());
    for (size_t i = 0; i < net.layers.size(); ++i) outputs.emplace_back(c, "scorer layer " + net.layers[i].name);
    auto upload = [&](const std::vector<float>& v, const std::string& label) {
      gpu::Buffer b(c, std::max<size_t>(v.size(), 1) * sizeof(float), label);
      if (!v.empty()) b.upload(v);
      return b;
    };
    for (size_t i = 0; i < net.layers.size(); ++i) {
      const Layer& l = net.layers[i];
      DeviceLayer& d = layers[i];
      if (l.type == OpType::SqueezeExcite) {
        d.weights.emplace(upload(pack_squeeze_excite(l), l.name + " se weights"));
      } else if (l.type == OpType::Conv2d || l.type == OpType::Depthwise || l.type == OpType::Pointwise) {
        d.weights.emplace(upload(l.weights, l.name + " weights"));
        d.bias.emplace(upload(l.bias.empty() ? std::vector<float>(size_t(l.out_channels), 0.0f) : l.bias, l.name + " bias"));
      }
    }
    // Fold a projection into its residual Add when nothing else reads the projection.
    std::vector<int> readers(net.layers.size(), 0);
    for (const Layer& l : net.layers)
      for (int in : l.inputs)
        if (in != kNetworkInput) ++readers[in];
    for (const Tap& t : net.taps) ++readers[t.layer];
    for (size_t i = 0; i < net.layers.size(); ++i) {
      const Layer& l = net.layers[i];
      if (l.type != OpType::Add) continue;
      for (int side = 0; side < 2; ++side) {
        const int j = l.inputs[side];
        if (j == kNetworkInput || readers[j] != 1) continue;
        const Layer& p = net.layers[j];
        if (p.type != OpType::Pointwise || p.activation != Activation::None) continue;
        layers[i].fused_pointwise = j;
        layers[i].residual = l.inputs[1 - side];
        layers[j].skipped = true;
        break;
      }
    }
  }

  const gpu::Buffer& source(int index, const gpu::Buffer& in) {
    return index == kNetworkInput ? in : outputs[index].at_least(4);  // already sized by its producer
  }

  // Records every layer on `in` ([C][batch][h][w]); outputs[i] hold the results.
  void record_network(const Network& net, const gpu::Buffer& in, int h, int w, int batch) {
    const std::vector<Shape> shapes = net.layer_shapes(h, w);
    const Shape in_shape{net.input_channels, h, w};
    auto shape_of = [&](int index) { return index == kNetworkInput ? in_shape : shapes[index]; };
    for (size_t i = 0; i < net.layers.size(); ++i) {
      const Layer& l = net.layers[i];
      DeviceLayer& d = layers[i];
      if (d.skipped) continue;
      const Shape s = shapes[i];
      const std::size_t count = std::size_t(s.channels) * batch * s.height * s.width;
      const gpu::Buffer& out = outputs[i].at_least(std::max<std::size_t>(count, 1) * sizeof(float));
      const gpu::Buffer& x = source(l.inputs[0], in);
      const Shape xs = shape_of(l.inputs[0]);
      const int pixels = batch * s.height * s.width;
      switch (l.type) {
        case OpType::Conv2d:
        case OpType::Depthwise:
          cmd.stage(to_string(l.type));
          ops.conv(cmd, l, *d.weights, *d.bias, x, xs, batch, out);
          break;
        case OpType::Pointwise:
          cmd.stage("pointwise");
          ops.pointwise(cmd, l.out_channels, pixels, l.in_channels, l.activation, *d.weights, *d.bias, x, nullptr, out);
          break;
        case OpType::SqueezeExcite: {
          cmd.stage("squeeze_excite");
          const std::size_t planes = std::size_t(s.channels) * batch * sizeof(float);
          ops.squeeze_excite(cmd, l, *d.weights, x, xs, batch, means.at_least(planes), gates.at_least(planes), out);
          break;
        }
        case OpType::Activation:
          cmd.stage("activation");
          ops.eltwise(cmd, x, nullptr, out, count, l.activation);
          break;
        case OpType::Add:
          if (d.fused_pointwise >= 0) {
            const Layer& p = net.layers[d.fused_pointwise];
            const DeviceLayer& pd = layers[d.fused_pointwise];
            cmd.stage("pointwise");
            ops.pointwise(cmd, p.out_channels, pixels, p.in_channels, l.activation, *pd.weights, *pd.bias,
                          source(p.inputs[0], in), &source(d.residual, in), out);
          } else {
            cmd.stage("add");
            ops.eltwise(cmd, x, &source(l.inputs[1], in), out, count, l.activation);
          }
          break;
      }
    }
  }

  // Uploads `images` (equal size, RGB) as [B][h][w][3] and records resize to S x S
  // ([3][B][S][S] in `rgb`) and normalisation into `input`.
  void record_prepare(const Network& net, const std::vector<const Image*>& images) {
    const Image& first = *images[0];
    const int b_n = int(images.size()), s = net.input.size;
    const std::size_t per = first.pixels.size();
    const gpu::Buffer& img = image.at_least(per * b_n * sizeof(float));
    for (int b = 0; b < b_n; ++b) img.upload(images[b]->pixels.data(), per * sizeof(float), per * b * sizeof(float));
    const std::size_t out = std::size_t(3) * b_n * s * s;
    const gpu::Buffer& tmp = rgb_tmp.at_least(std::size_t(3) * b_n * first.height * s * sizeof(float));
    const gpu::Buffer& r = rgb.at_least(out * sizeof(float));
    cmd.stage("resize");
    ops.resize(cmd, img, PlaneLayout::interleaved_rgb(b_n, first.height, first.width), 3 * b_n, first.height,
               first.width, s, s, tmp, r);
    cmd.stage("normalize");
    ops.normalize(cmd, r, input.at_least(out * sizeof(float)), net.input, s * s, b_n);
  }

  // A batch-1 tensor is one contiguous [C][H][W] range: one download.
  static Tensor download_tensor(const gpu::Buffer& buffer, Shape shape) {
    Tensor t(shape.channels, shape.height, shape.width);
    buffer.download(t.data.data(), t.data.size() * sizeof(float), 0);
    return t;
  }

  DeviceFeatures collect(const Network& net, const gpu::Buffer& in, int h, int w) {
    DeviceFeatures f;
    f.input = download_tensor(in, {net.input_channels, h, w});
    const std::vector<Shape> shapes = net.layer_shapes(h, w);
    for (size_t t = 0; t < net.taps.size() && t < f.taps.size(); ++t)
      f.taps[t] = download_tensor(outputs[net.taps[t].layer].at_least(4), shapes[net.taps[t].layer]);
    return f;
  }
};

static void check_rgb(const Image& img, const char* what) {
  if (img.channels != 3) throw Error(std::string("scorer: ") + what + " must be RGB, got " + std::to_string(img.channels) + " channels");
  if (img.empty()) throw Error(std::string("scorer: ") + what + " image is empty");
}

static Network checked(Network net) {
  net.validate();
  if (net.taps.size() > 4) throw Error(net.name + ": the scorer takes at most four taps");
  return net;
}

Scorer::Scorer(const gpu::Context& ctx, const ScorerOptions& options)
    : Scorer(ctx, load_backbone(options), options.kernels, options.map) {}

Scorer::Scorer(const gpu::Context& ctx, Network network, DeviceOps::Choice kernels, MapOptions map)
    : net_(checked(std::move(network))), map_(map), impl_(std::make_unique<Impl>(ctx, net_, kernels)) {
  validate(map_);
}

Scorer::~Scorer() = default;

DeviceFeatures Scorer::features(const Image& rgb) {
  check_rgb(rgb, "input");
  if (net_.input_channels != 3) throw Error(net_.name + ": takes " + std::to_string(net_.input_channels) + " channels");
  Impl& m = *impl_;
  m.record_prepare(net_, {&rgb});
  const int s = net_.input.size;
  const gpu::Buffer& in = m.input.at_least(4);
  m.record_network(net_, in, s, s, 1);
  m.cmd.submit_and_wait();
  m.times = m.cmd.stage_times();
  return m.collect(net_, in, s, s);
}

DeviceFeatures Scorer::features(const Tensor& input) {
  if (input.channels != net_.input_channels || input.height <= 0 || input.width <= 0)
    throw Error(net_.name + ": input tensor must have " + std::to_string(net_.input_channels) + " channels");
  Impl& m = *impl_;
  const gpu::Buffer& in = m.input.at_least(input.data.size() * sizeof(float));
  in.upload(input.data);
  m.record_network(net_, in, input.height, input.width, 1);
  m.cmd.submit_and_wait();
  m.times = m.cmd.stage_times();
  return m.collect(net_, in, input.height, input.width);
}

AnomalyMap Scorer::anomaly_map(const Image& query, const Image& render) {
  check_rgb(query, "query");
  check_rgb(render, "render");
  if (query.width != render.width || query.height != render.height)
    throw Error("anomaly map: query " + std::to_string(query.width) + "x" + std::to_string(query.height) +
                " and render " + std::to_string(render.width) + "x" + std::to_string(render.height) + " differ in size");
  if (net_.input_channels != 3) throw Error(net_.name + ": takes " + std::to_string(net_.input_channels) + " channels");
  Impl& m = *impl_;
  const int s = net_.input.size;
  const std::size_t plane = std::size_t(s) * s;
  m.record_prepare(net_, {&query, &render});
  const gpu::Buffer& in = m.input.at_least(4);
  m.record_network(net_, in, s, s, 2);

  m.cmd.stage("map");
  const gpu::Buffer& sum = m.map_sum.at_least(plane * sizeof(float));
  const InputSpec imagenet = imagenet_input(s);
  float w[3];
  for (int c = 0; c < 3; ++c) w[c] = 1.0f / (imagenet.std[c] * imagenet.std[c]);
  const gpu::Buffer& rgb = m.rgb.at_least(4);
  m.ops.squared_difference(m.cmd, rgb, 3, int(plane), sum, false, w);
  if (map_.colour_weight > 0.0f) {
    m.cmd.stage("colour");
    // [3][2][S*S] query/render RGB, blurred plane by plane, into the colour term.
    const gpu::Buffer& blurred = m.colour.at_least(6 * plane * sizeof(float));
    m.ops.blur(m.cmd, rgb, s, s, colour_blur_taps(map_.colour_sigma), map_.colour_sigma,
               m.colour_tmp.at_least(6 * plane * sizeof(float)), blurred, 6);
    m.ops.lab_squared_difference(m.cmd, blurred, int(plane), sum, true, map_.colour_weight, map_.colour_metric);
    m.cmd.stage("map");
  }
  const std::vector<Shape> shapes = net_.layer_shapes(s, s);
  for (const Tap& t : net_.taps) {
    const Shape ts = shapes[t.layer];
    const int tp = ts.height * ts.width;
    const gpu::Buffer& diff = m.tap_diff.at_least(std::size_t(tp) * sizeof(float));
    m.ops.squared_difference(m.cmd, m.outputs[t.layer].at_least(4), ts.channels, tp, diff, false);
    m.ops.resize(m.cmd, diff, PlaneLayout::planar(ts.height, ts.width), 1, ts.height, ts.width, s, s,
                 m.tap_tmp.at_least(std::size_t(ts.height) * s * sizeof(float)), sum, true);
  }
  const gpu::Buffer& out = m.map.at_least(plane * sizeof(float));
  m.ops.blur(m.cmd, sum, s, s, kBlurTaps, kBlurSigma, m.map_tmp.at_least(plane * sizeof(float)), out);
  m.cmd.submit_and_wait();
  m.times = m.cmd.stage_times();

  AnomalyMap map;
  map.width = map.height = s;
  map.values = out.download<float>(plane);
  if (map_.subtract_p90) subtract_percentile_90(map);  // one selection over 50 k values: cheaper on the host
  map.score = *std::max_element(map.values.begin(), map.values.end());
  return map;
}

std::vector<gpu::StageTime> Scorer::last_stage_times() const { return impl_->times; }

}  // namespace splatpose::scoring
