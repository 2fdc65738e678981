#include "cli/pipeline/pose_refinement.hpp"

#include <algorithm>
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

std::optional<double> pose_loss_limit(const std::vector<double>& holdout_losses, double margin) {
  if (holdout_losses.empty()) return std::nullopt;
  return margin * *std::max_element(holdout_losses.begin(), holdout_losses.end());
}

pose::ViewBank make_view_bank(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                              const Eigen::Vector3d& centre, const std::vector<Pose>& references) {
  return pose::ViewBank(renderer, model, camera, pose::pyramid_levels(camera, pose::RefineOptions{}).front(),
                        references, centre);
}

void refine_localization(sfm::Localization& l, pose::PoseRefiner& refiner, render::Renderer& renderer,
                         const render::DeviceModel& model, const Intrinsics& camera, const Image& query,
                         const RefineStarts& starts) {
  // PnP's pose first where there is one (the one to beat), then the virtual views' and the
  // retrieved references' poses; what each start is, for the message.
  auto same = [](const Pose& a, const Pose& b) {
    return rotation_error_deg(a, b) <= 1e-9 && (a.t - b.t).norm() <= 1e-12;
  };
  struct Starts {
    std::vector<Pose> poses;
    std::vector<const char*> kinds;
    void add(const Pose& p, const char* kind) { poses.push_back(p), kinds.push_back(kind); }
  } from, rest;
  const bool pnp = l.status == "pnp";
  from.add(l.cam_from_world, pnp ? "PnP's pose" : "the top-1 reference's pose");
  const char* virtual_view = "a virtual view's pose";
  const char* reference = "a retrieved reference's pose";
  const std::vector<Pose> virtual_views =
      starts.bank ? starts.bank->nearest(query, starts.bank_first + starts.bank_second) : std::vector<Pose>{};
  for (std::size_t i = 0; i < virtual_views.size(); ++i)
    (i < starts.bank_first ? from : rest).add(virtual_views[i], virtual_view);
  const std::size_t first_round = starts.first_round + from.poses.size() - 1;
  for (const Pose& p : l.retrieved) {
    if (same(p, l.cam_from_world)) continue;
    (from.poses.size() < first_round ? from : rest).add(p, reference);
  }
  pose::Refinement r = refiner.refine(renderer, model, camera, query, from.poses);
  double ms = r.ms;
  std::string was = r.start != 0 ? "start " + std::to_string(r.start + 1) + " of " +
                                       std::to_string(from.poses.size()) + " (" + from.kinds[r.start] + ")"
                    : pnp ? "PnP's pose (" + std::to_string(l.inliers) + " inliers)"
                          : from.kinds[0];
  if (starts.loss_limit && r.loss > *starts.loss_limit && !rest.poses.empty()) {
    std::vector<Pose> again{r.cam_from_world};
    again.insert(again.end(), rest.poses.begin(), rest.poses.end());
    const pose::Refinement second = refiner.refine(renderer, model, camera, query, again);
    ms += second.ms;
    const bool elsewhere = second.improved && second.start != 0;
    char why[192];
    std::snprintf(why, sizeof why,
                  " (the first round ended at loss %.4f, above the limit %.4f; a second round of %zu more starts %s)",
                  r.loss, *starts.loss_limit, rest.poses.size(), elsewhere ? "found a better pose" : "found none better");
    if (second.improved) {  // from elsewhere, or the first round's pose descended further
      r.cam_from_world = second.cam_from_world;
      r.loss = second.loss;
      r.improved = true;
    }
    was = (elsewhere ? std::string("a second-round start (") + rest.kinds[second.start - 1] + ")" : was) + why;
  }
  l.photometric_ms = ms;
  l.ms += ms;
  if (!r.improved) return;
  char loss[96];
  std::snprintf(loss, sizeof loss, ": loss %.4f -> %.4f at %dx%d", r.initial_loss, r.loss, r.width, r.height);
  l.message = "photometric refinement from " + was + loss + (l.message.empty() ? "" : "; " + l.message);
  l.status = "refined";
  l.cam_from_world = r.cam_from_world;
}

}  // namespace splatpose::pipeline
