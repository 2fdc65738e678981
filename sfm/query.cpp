// What both localisation paths do to a query before matching.
#include "sfm/query.hpp"

#include <algorithm>
#include <cmath>
#include <utility>

#include "engine/core/error.hpp"
#include "sfm/features.hpp"

namespace splatpose::sfm {

Prepared prepare(const Image& in, const Intrinsics& k) {
  Prepared p;
  if (in.empty() || in.width <= 0 || in.height <= 0) {
    p.message = "empty image";
    return p;
  }
  if (in.channels < 1 || in.channels > 4) {
    p.message = std::to_string(in.channels) + " channels (expected grey, RGB or RGBA)";
    return p;
  }
  Image rgb = in.channels == 3 ? in : to_rgb_over(in, 1.0f);
  if (rgb.width != k.width || rgb.height != k.height) {
    const double a = double(rgb.width) / rgb.height, b = double(k.width) / k.height;
    if (std::abs(a / b - 1.0) > 0.01) {
      p.message = "image is " + std::to_string(rgb.width) + "x" + std::to_string(rgb.height) +
                  ", the model's camera is " + std::to_string(k.width) + "x" + std::to_string(k.height) +
                  " (another aspect ratio)";
      return p;
    }
    rgb = resize_image(rgb, k.width, k.height);
  }
  p.ok = true;
  p.rgb = std::move(rgb);
  return p;
}

bool is_uniform(const std::vector<float>& global) {
  for (float v : global)
    if (v != 0.0f) return false;
  return true;
}

// Retrieval: indices of the top-k references by cosine similarity of global descriptors,
// most similar first.
std::vector<int> retrieve_references(const ReferenceIndex& index, const std::vector<float>& global, int top_k) {
  std::vector<std::pair<float, int>> scores;
  scores.reserve(index.references.size());
  for (size_t r = 0; r < index.references.size(); ++r) {
    const std::vector<float>& g = index.references[r].global;
    float s = 0;
    for (int i = 0; i < kThumbSize; ++i) s += g[i] * global[i];
    scores.emplace_back(-s, int(r));
  }
  const int k = std::clamp(top_k, 1, int(scores.size()));
  std::partial_sort(scores.begin(), scores.begin() + k, scores.end());
  std::vector<int> out;
  for (int i = 0; i < k; ++i) out.push_back(scores[i].second);
  return out;
}

}  // namespace splatpose::sfm
