#include "cli/pipeline/pose_refinement.hpp"

#include <cstdio>

namespace splatpose::pipeline {

std::optional<RefineMode> parse_refine_mode(const std::string& name) {
  if (name == "auto") return RefineMode::automatic;
  if (name == "always") return RefineMode::always;
  if (name == "never") return RefineMode::never;
  return std::nullopt;
}

bool wants_refinement(const sfm::Localization& l, RefineMode mode) {
  if (mode == RefineMode::never || l.status == "failed" || l.status == "given" || l.status == "refined") return false;
  return mode == RefineMode::always || l.status != "pnp" || l.inliers < kFewInliers;
}

void refine_localization(sfm::Localization& l, pose::PoseRefiner& refiner, render::Renderer& renderer,
                         const render::DeviceModel& model, const Intrinsics& camera, const Image& query,
                         std::size_t starts) {
  // PnP's pose first where there is one (the one to beat), then the retrieved references'.
  std::vector<Pose> from{l.cam_from_world};
  for (const Pose& p : l.retrieved) {
    if (from.size() >= starts) break;
    if (rotation_error_deg(p, l.cam_from_world) > 1e-9 || (p.t - l.cam_from_world.t).norm() > 1e-12) from.push_back(p);
  }
  const pose::Refinement r = refiner.refine(renderer, model, camera, query, from);
  l.photometric_ms = r.ms;
  l.ms += r.ms;
  if (!r.improved) return;
  const bool pnp = l.status == "pnp";
  const std::string was = r.start != 0 ? "start " + std::to_string(r.start + 1) + " of " + std::to_string(from.size()) +
                                             " (a retrieved reference's pose)"
                          : pnp ? "PnP's pose (" + std::to_string(l.inliers) + " inliers)"
                                : "the top-1 reference's pose";
  char loss[96];
  std::snprintf(loss, sizeof loss, ": loss %.4f -> %.4f at %dx%d", r.initial_loss, r.loss, r.width, r.height);
  l.message = "photometric refinement from " + was + loss + (l.message.empty() ? "" : "; " + l.message);
  l.status = "refined";
  l.cam_from_world = r.cam_from_world;
}

}  // namespace splatpose::pipeline
