#pragma once
// The device scorer: the backbone (a Network, see network.hpp) and the anomaly map of
// anomaly_map.hpp run by our compute shaders. Each call records the whole
// job (resize, normalise, every layer, the map) into one command buffer and submits once;
// device buffers are kept and reused, so after the first image of a size nothing is
// allocated but the engine's per-submission descriptor sets.
#include <array>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "engine/dataset/image.hpp"
#include "engine/vk/commands.hpp"
#include "scoring/anomaly_map.hpp"
#include "scoring/device_ops.hpp"
#include "scoring/cnn/network.hpp"
#include "scoring/cnn/tensor.hpp"

namespace splatpose::scoring {

struct ScorerOptions {
  // Empty = default: <backbone>.safetensors in the first folder of weights_search_path()
  // that has it (default_weights_path).
  std::filesystem::path weights;
  std::string backbone = "mobilenet_v2";  // or "efficientnet_b4" (user-supplied weights)
  DeviceOps::Choice kernels;              // default: by device type (benchmarks compare variants)
  MapOptions map;                         // the anomaly map's colour term
};

// The folders weights are looked for in, in order: $SPLATPOSE_WEIGHTS_DIR, the XDG data
// folder ($XDG_DATA_HOME, else ~/.local/share)/splatpose, share/splatpose beside the
// binary's bin/ (an install or the .deb, wherever its prefix),
// and the source tree's assets/weights (for binaries run from the build tree).
std::vector<std::filesystem::path> weights_search_path();
// <backbone>.safetensors in the first of them that has it (the first folder when none has).
std::filesystem::path default_weights_path(const std::string& backbone = "mobilenet_v2");
// SHA-256 of the weights file ci/fetch-weights.sh converts for `backbone` (the pinned
// conversion), or "" where none is pinned (EfficientNet-B4 is user-supplied).
std::string pinned_weights_sha256(const std::string& backbone);
// The backbone network from its weights file; Error naming the file and how to get it.
Network load_backbone(const ScorerOptions& options);

struct DeviceFeatures {
  Tensor input;               // the backbone input: 3 x S x S, normalised as the backbone expects
  std::array<Tensor, 4> taps;  // strides 2, 4, 8, 16
};

class Scorer {
 public:
  Scorer(const gpu::Context& ctx, const ScorerOptions& options = {});
  // Any network with up to four taps (tests: single layers, random EfficientNet-B4).
  Scorer(const gpu::Context& ctx, Network network, DeviceOps::Choice kernels = {}, MapOptions map = {});
  ~Scorer();
  Scorer(const Scorer&) = delete;
  Scorer& operator=(const Scorer&) = delete;

  // RGB in [0, 1], any size: resized to S x S on the device (resize_linear), normalised.
  DeviceFeatures features(const Image& rgb);
  // An already prepared input (channels x H x W, any H, W the network accepts).
  DeviceFeatures features(const Tensor& input);
  // S x S map (S = network input size, 224); score = max. Both RGB [0, 1] of equal size.
  // Map = ImageNet-normalised RGB squared difference + upsampled tap squared differences
  // + the colour term, blurred; the same definition as anomaly_map_reference.
  AnomalyMap anomaly_map(const Image& query, const Image& render);

  // GPU time per op kind of the last call (conv2d, depthwise, pointwise, ..., map).
  std::vector<gpu::StageTime> last_stage_times() const;
  const Network& network() const { return net_; }
  const MapOptions& map_options() const { return map_; }

 private:
  struct Impl;
  Network net_;
  MapOptions map_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace splatpose::scoring
