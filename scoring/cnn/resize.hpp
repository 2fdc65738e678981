#pragma once
// The one resize the scorer uses, on the host (the reference for shaders/scoring/resize_axis.comp).
#include <vector>

namespace splatpose::scoring {

// Separable linear resize of one row-major plane, x pass then y pass. Along an axis that
// shrinks: antialiased bilinear (triangle filter widened by the scale, normalised over the
// in-range taps: PyTorch interpolate(antialias=True) / PIL BILINEAR). Along an axis that
// grows or keeps its size: bilinear with align_corners=false and the source index clamped
// at 0 (same as resize_bilinear; same size is the identity).
std::vector<float> resize_linear(const std::vector<float>& plane, int in_h, int in_w, int out_h, int out_w);

}  // namespace splatpose::scoring
