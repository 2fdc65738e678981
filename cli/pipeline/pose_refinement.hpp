#pragma once
// Where detect and localize refine a localisation photometrically (pose/refiner.hpp), and
// what a refined localisation says.
#include <optional>
#include <string>

#include "engine/dataset/image.hpp"
#include "engine/pose/refiner.hpp"
#include "sfm/localizer.hpp"

namespace splatpose::pipeline {

// auto: where PnP failed or kept fewer than kFewInliers inliers (a pose resting on so few
// points is often off by degrees); always: every localised query; never.
enum class RefineMode { automatic, always, never };
inline constexpr int kFewInliers = 40;
// "auto", "always", "never"; nullopt for anything else.
std::optional<RefineMode> parse_refine_mode(const std::string& name);

bool wants_refinement(const sfm::Localization& l, RefineMode mode);

// Refines `l` against `query` (RGB at `camera`'s aspect) from its own pose and the first
// references it retrieved (at most `starts` poses in all): status "refined" where a pose
// with a lower photometric loss was found, the reason in message; the time in
// photometric_ms, added to ms.
void refine_localization(sfm::Localization& l, pose::PoseRefiner& refiner, render::Renderer& renderer,
                         const render::DeviceModel& model, const Intrinsics& camera, const Image& query,
                         std::size_t starts = 3);

}  // namespace splatpose::pipeline
