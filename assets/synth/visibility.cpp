#include "assets/synth/visibility.hpp"

#include <cmath>

#include "engine/core/error.hpp"

namespace splatpose::synth {

namespace {

constexpr double kPi = 3.14159265358979323846;

double degrees(double rad) { return rad * 180.0 / kPi; }
double radians(double deg) { return deg * kPi / 180.0; }

// Hue angle in degrees, [0, 360); 0 for a neutral colour.
double hue(double b, double a) {
  if (a == 0 && b == 0) return 0;
  const double h = degrees(std::atan2(b, a));
  return h < 0 ? h + 360 : h;
}

}  // namespace

double ciede2000(const Lab& x, const Lab& y) {
  const double c1 = std::hypot(x.a, x.b), c2 = std::hypot(y.a, y.b);
  const double c_mean7 = std::pow((c1 + c2) / 2, 7);
  const double g = 0.5 * (1 - std::sqrt(c_mean7 / (c_mean7 + std::pow(25.0, 7))));
  const double a1 = (1 + g) * x.a, a2 = (1 + g) * y.a;
  const double cp1 = std::hypot(a1, x.b), cp2 = std::hypot(a2, y.b);
  const double hp1 = hue(x.b, a1), hp2 = hue(y.b, a2);

  const double dL = y.L - x.L, dC = cp2 - cp1;
  double dh = 0;
  if (cp1 * cp2 != 0) {
    dh = hp2 - hp1;
    if (dh > 180) dh -= 360;
    else if (dh < -180) dh += 360;
  }
  const double dH = 2 * std::sqrt(cp1 * cp2) * std::sin(radians(dh / 2));

  const double L_mean = (x.L + y.L) / 2, cp_mean = (cp1 + cp2) / 2;
  double hp_mean = hp1 + hp2;
  if (cp1 * cp2 != 0) {
    if (std::abs(hp1 - hp2) <= 180) hp_mean /= 2;
    else hp_mean = hp1 + hp2 < 360 ? (hp1 + hp2 + 360) / 2 : (hp1 + hp2 - 360) / 2;
  }
  const double t = 1 - 0.17 * std::cos(radians(hp_mean - 30)) + 0.24 * std::cos(radians(2 * hp_mean)) +
                   0.32 * std::cos(radians(3 * hp_mean + 6)) - 0.20 * std::cos(radians(4 * hp_mean - 63));
  const double d_theta = 30 * std::exp(-std::pow((hp_mean - 275) / 25, 2));
  const double cp_mean7 = std::pow(cp_mean, 7);
  const double rc = 2 * std::sqrt(cp_mean7 / (cp_mean7 + std::pow(25.0, 7)));
  const double l50 = (L_mean - 50) * (L_mean - 50);
  const double sl = 1 + 0.015 * l50 / std::sqrt(20 + l50);
  const double sc = 1 + 0.045 * cp_mean;
  const double sh = 1 + 0.015 * cp_mean * t;
  const double rt = -std::sin(radians(2 * d_theta)) * rc;
  const double l = dL / sl, c = dC / sc, h = dH / sh;
  return std::sqrt(l * l + c * c + h * h + rt * c * h);
}

double mean_ciede2000(const Image& image, const Image& clean, const Image& mask) {
  if (image.channels != 3 || clean.channels != 3 || mask.channels != 1)
    throw Error("defect visibility: need two RGB images and a one-channel mask");
  if (image.width != clean.width || image.height != clean.height || image.width != mask.width ||
      image.height != mask.height)
    throw Error("defect visibility: image, clean twin and mask differ in size");
  double sum = 0;
  long count = 0;
  for (int y = 0; y < image.height; ++y)
    for (int x = 0; x < image.width; ++x) {
      if (!(mask.at(x, y, 0) > 0)) continue;
      const Lab p = srgb_to_lab(image.at(x, y, 0), image.at(x, y, 1), image.at(x, y, 2));
      const Lab q = srgb_to_lab(clean.at(x, y, 0), clean.at(x, y, 1), clean.at(x, y, 2));
      sum += ciede2000(p, q);
      ++count;
    }
  return count ? sum / double(count) : 0.0;
}

}  // namespace splatpose::synth
