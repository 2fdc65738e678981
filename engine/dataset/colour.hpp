#pragma once
// CIELAB, the CIE's perceptual colour space: used where a colour difference must match
// what an inspector sees (defect visibility, the anomaly map's colour term).

namespace splatpose {

struct Lab {
  double L = 0, a = 0, b = 0;
};

// sRGB-encoded RGB in [0, 1] -> CIELAB under D65 (IEC 61966-2-1 transfer curve).
Lab srgb_to_lab(double r, double g, double b);

}  // namespace splatpose
