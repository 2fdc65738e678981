#pragma once
// The model's expected error, in object space so that it holds at any pose: a scoring
// candidate study_scoring measures (rejected for the product: standardising the map by
// it lowered the image AUROC, see scoring/README.md).
//
// The anomaly maps of good views (all error, no defect) are splatted back onto the
// Gaussians that drew each pixel: E_g = sum_p w_gp m_p / sum_p w_gp over every view, with
// w_gp the blending weight T * alpha of Gaussian g at pixel p. Those sums are exactly the
// colour gradients of one backward pass with dL/dC = (m, 1, 0) on a grey copy of the model
// (grey so that no colour is clamped; the weights depend on geometry and opacity only).
// At a query pose the renderer composites E_g like a colour (expected_error_model), and
// the study standardises the map by it.
#include <cstddef>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/render/backward.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/model.hpp"
#include "scoring/anomaly_map.hpp"

namespace splatpose::scoring {

struct ExpectedError {
  std::vector<float> per_gaussian;  // E_g, one per Gaussian of the model it was made for
  float background = 0.0f;          // mean map value where the model draws nothing
  int views = 0;                    // good views it was measured on
};

class ExpectedErrorAccumulator {
 public:
  // `model` is the trained model; a grey, degree-0 copy of it is uploaded here.
  ExpectedErrorAccumulator(const gpu::Context& ctx, const splat::GaussianModel& model);
  // One good view: its anomaly map (any size: resized bilinearly to the camera's) against
  // the render at `cam_from_world`.
  void add_view(const Intrinsics& camera, const Pose& cam_from_world, const AnomalyMap& map);
  // E_g = numerator / weight; Gaussians that drew no pixel of any view get the mean over
  // all weight (the object's typical error), never 0.
  ExpectedError result() const;

 private:
  render::DeviceModel grey_;
  render::Renderer renderer_;
  render::Backward backward_;
  render::Gradients grads_;
  gpu::ScratchBuffer grad_color_;  // dL/dC of the current view, reused across views
  gpu::Commands cmd_;
  std::vector<double> numerator_, weight_;
  double background_sum_ = 0, background_weight_ = 0;
  int views_ = 0;
};

// The model whose colour (every channel) is E_g / scale at degree 0: render it over a
// background of background / scale and multiply by scale for the expected map value.
splat::GaussianModel expected_error_model(const splat::GaussianModel& model, const ExpectedError& e, float scale);

}  // namespace splatpose::scoring
