#include "testkit/orbit_views.hpp"

#include <cmath>
#include <string>

#include "assets/synth/plan.hpp"
#include "engine/render/renderer.hpp"

namespace splatpose::testkit {

std::vector<train::TrainingView> orbit_views(const gpu::Context& ctx, const splat::GaussianModel& model, int count,
                                             int size) {
  render::DeviceModel dm(ctx);
  dm.upload(model);
  render::Renderer renderer(ctx);
  std::vector<train::TrainingView> views;
  for (int i = 0; i < count; ++i) {
    const double az = 2 * M_PI * i / count, el = i % 2 ? 0.4 : -0.2;
    const Eigen::Vector3d eye = 3.0 * Eigen::Vector3d(std::cos(az) * std::cos(el), std::sin(az) * std::cos(el), std::sin(el));
    train::TrainingView v{"view" + std::to_string(i), {}, Intrinsics{size, size, 1.3 * size, 1.3 * size, size / 2.0, size / 2.0},
                          synth::look_at(eye, Eigen::Vector3d::Zero())};
    v.rgb = renderer.render(dm, v.camera, v.cam_from_world).rgb;
    views.push_back(std::move(v));
  }
  return views;
}

}  // namespace splatpose::testkit
