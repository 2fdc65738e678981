#include "engine/dataset/distortion.hpp"

#include <algorithm>
#include <cmath>

#include "engine/core/error.hpp"

namespace splatpose {

Eigen::Vector2d distort(const Distortion& d, const Eigen::Vector2d& xy) {
  const double x = xy.x(), y = xy.y(), r2 = x * x + y * y;
  const double radial = 1 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  return {x * radial + 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x * x),
          y * radial + d.p1 * (r2 + 2 * y * y) + 2 * d.p2 * x * y};
}

std::string distortion_problem(const Distortion& d, const Intrinsics& k) {
  // The farthest corner from the principal point, in normalised coordinates.
  double r_max = 0;
  for (double u : {0.0, double(k.width)})
    for (double v : {0.0, double(k.height)}) r_max = std::max(r_max, std::hypot((u - k.cx) / k.fx, (v - k.cy) / k.fy));
  // d/dr of r (1 + k1 r^2 + k2 r^4 + k3 r^6) = 1 + 3 k1 r^2 + 5 k2 r^4 + 7 k3 r^6 must stay positive.
  constexpr int kSteps = 256;
  for (int i = 0; i <= kSteps; ++i) {
    const double r = r_max * i / kSteps, r2 = r * r;
    if (1 + r2 * (3 * d.k1 + r2 * (5 * d.k2 + r2 * 7 * d.k3)) <= 0)
      return "the radial distortion (k1 " + std::to_string(d.k1) + ", k2 " + std::to_string(d.k2) + ", k3 " +
             std::to_string(d.k3) + ") folds back at " + std::to_string(r) +
             " focal lengths from the centre, inside the image: two rays would meet one pixel";
  }
  if (std::abs(d.p1) > 0.1 || std::abs(d.p2) > 0.1)
    return "tangential distortion p1 " + std::to_string(d.p1) + ", p2 " + std::to_string(d.p2) +
           " is beyond 0.1, more than a lens decentres";
  return "";
}

Image undistort(const Image& in, const Intrinsics& k, const Distortion& d, bool nearest) {
  if (in.width != k.width || in.height != k.height)
    throw Error("undistort: the image is " + std::to_string(in.width) + "x" + std::to_string(in.height) +
                ", the camera " + std::to_string(k.width) + "x" + std::to_string(k.height));
  Image out(in.width, in.height, in.channels);
  const int w = in.width, h = in.height, c = in.channels;
  for (int j = 0; j < h; ++j)
    for (int i = 0; i < w; ++i) {
      // The output pixel's centre as a ray, through the lens, back to pixels of `in`
      // (centres at +0.5).
      const Eigen::Vector2d xd = distort(d, {(i + 0.5 - k.cx) / k.fx, (j + 0.5 - k.cy) / k.fy});
      const double u = xd.x() * k.fx + k.cx - 0.5, v = xd.y() * k.fy + k.cy - 0.5;
      float* o = &out.at(i, j, 0);
      if (nearest) {
        const int x = std::clamp(int(std::lround(u)), 0, w - 1), y = std::clamp(int(std::lround(v)), 0, h - 1);
        for (int ch = 0; ch < c; ++ch) o[ch] = in.at(x, y, ch);
        continue;
      }
      const double uc = std::clamp(u, 0.0, double(w - 1)), vc = std::clamp(v, 0.0, double(h - 1));
      const int x0 = std::min(int(uc), w - 2 < 0 ? 0 : w - 2), y0 = std::min(int(vc), h - 2 < 0 ? 0 : h - 2);
      const int x1 = std::min(x0 + 1, w - 1), y1 = std::min(y0 + 1, h - 1);
      const double fx = uc - x0, fy = vc - y0;
      for (int ch = 0; ch < c; ++ch)
        o[ch] = float((1 - fy) * ((1 - fx) * in.at(x0, y0, ch) + fx * in.at(x1, y0, ch)) +
                      fy * ((1 - fx) * in.at(x0, y1, ch) + fx * in.at(x1, y1, ch)));
    }
  return out;
}

Image pinhole_image(const Image& in, const Intrinsics& k, const Distortion& d) {
  return d.any() ? undistort(in, k.scaled_to(in.width, in.height), d) : in;
}

}  // namespace splatpose
