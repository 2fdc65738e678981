#pragma once
// The training tests' target images, rendered by the device renderer.
#include <vector>

#include "engine/splat/model.hpp"
#include "engine/train/trainer.hpp"
#include "engine/vk/context.hpp"

namespace splatpose::testkit {

// `count` square views of `model`, rendered on `ctx`: cameras 3 units from the origin and
// looking at it, spread in azimuth, alternately 0.4 rad above and 0.2 below the equator,
// focal length 1.3 x size.
std::vector<train::TrainingView> orbit_views(const gpu::Context& ctx, const splat::GaussianModel& model, int count,
                                             int size);

}  // namespace splatpose::testkit
