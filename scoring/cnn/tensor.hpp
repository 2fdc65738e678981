#pragma once
// A feature map as the scorer passes it around: one image, channels-first (CHW), float.
#include <cstddef>
#include <vector>

namespace splatpose::scoring {

struct Tensor {
  int channels = 0;
  int height = 0;
  int width = 0;
  std::vector<float> data;  // channels * height * width, plane after plane

  Tensor() = default;
  Tensor(int c, int h, int w, float fill = 0.0f)
      : channels(c), height(h), width(w), data(static_cast<size_t>(c) * h * w, fill) {}

  size_t plane_size() const { return static_cast<size_t>(height) * width; }
  float* plane(int c) { return data.data() + c * plane_size(); }
  const float* plane(int c) const { return data.data() + c * plane_size(); }
  float& at(int c, int y, int x) { return data[(c * static_cast<size_t>(height) + y) * width + x]; }
  float at(int c, int y, int x) const { return data[(c * static_cast<size_t>(height) + y) * width + x]; }
  bool same_shape(const Tensor& o) const {
    return channels == o.channels && height == o.height && width == o.width;
  }
};

}  // namespace splatpose::scoring
