#pragma once
// The scorer's compute kernels, one record call each (shaders/scoring/*.comp). Feature
// maps on the device are [C][B][H][W] float buffers: the batch lives inside the channel,
// so a 1x1 convolution over B images is one matrix product with B*H*W columns and the
// spatial kernels see plain planes (plane index c*B + b). Exposed so the tests can check
// every kernel against the C++ reference; Scorer composes them.
#include <map>
#include <span>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "engine/vk/commands.hpp"
#include "scoring/anomaly_map.hpp"
#include "scoring/cnn/network.hpp"

namespace splatpose::scoring {

// Where resize reads element (plane p, y, x): (p / div) * s_q + (p % div) * s_r + y * sy + x * sx.
struct PlaneLayout {
  std::uint32_t div = 1, s_q = 0, s_r = 0, sy = 0, sx = 1;
  static PlaneLayout planar(int h, int w) { return {1, std::uint32_t(h * w), 0, std::uint32_t(w), 1}; }
  // B interleaved RGB images [B][h][w][3] read as planes p = c * B + b.
  static PlaneLayout interleaved_rgb(int batch, int h, int w) {
    return {std::uint32_t(batch), 1, std::uint32_t(h * w * 3), std::uint32_t(w * 3), 3};
  }
};

class DeviceOps {
 public:
  // How the convolutions read their weights. Staged: a tile in shared memory (GPUs;
  // pointwise.comp). Direct: from the storage buffer (pointwise.comp without barriers,
  // conv2d.comp). Uniform (CPU drivers): through uniform descriptors: the 1x1 kernel reads
  // weights, inputs, bias and residual as uniform texel buffers of vec4
  // (pointwise_texel.comp, for the shapes takes_pointwise_texel accepts), the dense one
  // its weights from a uniform buffer, 16 output channels per thread (conv2d_uniform.comp,
  // where conv_takes_uniform_weights); other shapes run Direct.
  enum class WeightsPath : std::uint32_t { Direct = 0, Staged = 1, Uniform = 2 };
  static bool supports(const gpu::DeviceInfo& info, WeightsPath path);
  // M, N and K multiples of 4 (vec4 texels), each operand within the device's texel-buffer size.
  static bool takes_pointwise_texel(const gpu::DeviceInfo& info, int m, int n, int k);
  // A dense convolution whose whole weight tensor fits one 64 KiB window.
  static bool conv_takes_uniform_weights(const Layer& layer);
  // Depthwise convolutions with 4 outputs per invocation (depthwise_x4.comp; CPU drivers)
  // where the input and output rows are multiples of 4 wide and the input (`in_floats`) and
  // weights fit the device's texel-buffer size; one output otherwise.
  static bool takes_depthwise_x4(const gpu::DeviceInfo& info, int in_w, int out_w, int pad_left,
                                 std::size_t in_floats, std::size_t weight_floats);
  // Which kernel variants to run; empty = the default for the device type (tests and
  // benchmarks pass each).
  struct Choice {
    std::optional<WeightsPath> weights;
    std::optional<bool> depthwise_x4;
  };
  explicit DeviceOps(const gpu::Context& ctx, Choice choice = {});
  WeightsPath weights_path() const { return weights_; }
  bool depthwise_x4() const { return depthwise_x4_; }
  // The kernel the last recording call dispatched ("" before any): lets the tests tell a
  // variant from its fallback, which compute the same numbers.
  const std::string& last_kernel() const { return last_kernel_; }

  // Conv2d / Depthwise: `layer` supplies kernel, stride, padding, activation and channel
  // counts; weights and bias already on the device.
  void conv(gpu::Commands& cmd, const Layer& layer, const gpu::Buffer& weights, const gpu::Buffer& bias,
            const gpu::Buffer& in, Shape in_shape, int batch, const gpu::Buffer& out);
  // out[M][N] = act(W[M][K] in[K][N] + bias (+ residual[M][N])).
  void pointwise(gpu::Commands& cmd, int m, int n, int k, Activation act, const gpu::Buffer& weights,
                 const gpu::Buffer& bias, const gpu::Buffer& in, const gpu::Buffer* residual, const gpu::Buffer& out);
  // Squeeze-excitation; `packed` = [W1][b1][W2][b2] (pack_squeeze_excite); means and gates
  // need channels * batch floats each.
  void squeeze_excite(gpu::Commands& cmd, const Layer& layer, const gpu::Buffer& packed, const gpu::Buffer& in,
                      Shape shape, int batch, const gpu::Buffer& means, const gpu::Buffer& gates,
                      const gpu::Buffer& out);
  // out = act(a + b), or act(a) when b is null.
  void eltwise(gpu::Commands& cmd, const gpu::Buffer& a, const gpu::Buffer* b, const gpu::Buffer& out,
               std::size_t count, Activation act);
  // [3][batch][plane] RGB -> (x - mean) / std.
  void normalize(gpu::Commands& cmd, const gpu::Buffer& in, const gpu::Buffer& out, const InputSpec& spec,
                 int plane_size, int batch);
  // Planes resized to out_h x out_w (x pass into `tmp`, then y pass into `out`, which it
  // overwrites or adds to). tmp needs planes * in_h * out_w floats.
  void resize(gpu::Commands& cmd, const gpu::Buffer& in, PlaneLayout layout, int planes, int in_h, int in_w,
              int out_h, int out_w, const gpu::Buffer& tmp, const gpu::Buffer& out, bool accumulate = false);
  // out (one plane) = / += sum_c weight_c (f[c][0] - f[c][1])^2 over a [C][2][plane] pair;
  // weight_c = rgb_weight[c] for c < 3 when given, else 1.
  void squared_difference(gpu::Commands& cmd, const gpu::Buffer& pair, int channels, int plane_size,
                          const gpu::Buffer& out, bool accumulate, const float* rgb_weight = nullptr);
  // out (one plane) = / += weight * d^T metric d, d = Lab(q) - Lab(r), over a [3][2][plane]
  // pair of sRGB planes in [0, 1] (CIELAB as srgb_to_lab).
  void lab_squared_difference(gpu::Commands& cmd, const gpu::Buffer& pair, int plane_size, const gpu::Buffer& out,
                              bool accumulate, float weight, const ColourMetric& metric = kDeltaE76Metric);
  // Separable Gaussian (gaussian_kernel(taps, sigma)), reflect padding, over `planes`
  // consecutive h x w planes: x into tmp, y into out (tmp and out hold all planes).
  void blur(gpu::Commands& cmd, const gpu::Buffer& in, int h, int w, int taps, float sigma, const gpu::Buffer& tmp,
            const gpu::Buffer& out, int planes = 1);

 private:
  // The cached kernel of `desc`; also sets last_kernel_.
  const gpu::Kernel& kernel(gpu::KernelDesc desc);
  gpu::Groups groups(std::uint64_t items, std::uint32_t wg) const;

  const gpu::Context* ctx_;
  std::uint32_t wg_;  // 1-D workgroup size of the elementwise kernels
  WeightsPath weights_;
  bool depthwise_x4_;
  gpu::KernelCache kernels_;
  std::string last_kernel_;
};

// [W1 se x c][b1 se][W2 c x se][b2 c] of a SqueezeExcite layer, as se_gate.comp reads it.
std::vector<float> pack_squeeze_excite(const Layer& layer);

inline constexpr int kMaxSqueezeChannels = 256;  // se_gate.comp's shared array

}  // namespace splatpose::scoring
