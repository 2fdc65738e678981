#pragma once
// Where detect and localize refine a localisation photometrically (pose/refiner.hpp), and
// what a refined localisation says.
#include <optional>
#include <string>
#include <vector>

#include "engine/dataset/image.hpp"
#include "engine/pose/refiner.hpp"
#include "engine/pose/view_bank.hpp"
#include "sfm/localizer.hpp"

namespace splatpose::pipeline {

// auto: where PnP failed or kept fewer than kFewInliers inliers (a pose resting on so few
// points is often off by degrees); always: every localised query; never.
enum class RefineMode { automatic, always, never };
inline constexpr int kFewInliers = 40;
// "auto", "always", "never"; nullopt for anything else.
std::optional<RefineMode> parse_refine_mode(const std::string& name);

bool wants_refinement(const sfm::Localization& l, RefineMode mode);

// model.json's pose_refinement.loss_limit: `margin` times the highest of the held-out
// views' losses at their known poses (PoseRefiner::fit_loss); nullopt without any.
inline constexpr double kLossLimitMargin = 2.0;
std::optional<double> pose_loss_limit(const std::vector<double>& holdout_losses, double margin = kLossLimitMargin);

// Which poses refine_localization starts from.
struct RefineStarts {
  // The first round: the localisation's own pose (PnP's, or the fallback's top-1
  // reference) and the next references it retrieved, this many poses in all; the bank's
  // best bank_first come on top.
  std::size_t first_round = 3;
  // A first round that ends above this loss has most likely stopped in a wrong minimum (a
  // right pose fits about as well as the model fits held-out views: model.json's
  // pose_loss_limit); a second round screens the rest of the retrieved references and the
  // bank's next bank_second views (see RefineOptions::race) and races the best of them
  // against the first round's result.
  std::optional<double> loss_limit;
  // Virtual views (pose/view_bank.hpp): the bank's `bank_first` best matches join the first
  // round, its next `bank_second` the second round's screening. None without a bank.
  const pose::ViewBank* bank = nullptr;
  std::size_t bank_first = 2, bank_second = 8;
};

// The view bank refinement against a model starts from (pose/view_bank.hpp): the
// references' poses orbited about the part's centre (pose::object_centre of the Gaussians),
// rendered at the refinement's coarsest pyramid level. Built once per model, where a query
// first needs refinement.
pose::ViewBank make_view_bank(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                              const Eigen::Vector3d& centre, const std::vector<Pose>& references);

// Refines `l` against `query` (RGB at `camera`'s aspect): status "refined" where a pose
// with a lower photometric loss was found, the reason in message; the time in
// photometric_ms, added to ms.
void refine_localization(sfm::Localization& l, pose::PoseRefiner& refiner, render::Renderer& renderer,
                         const render::DeviceModel& model, const Intrinsics& camera, const Image& query,
                         const RefineStarts& starts = {});

}  // namespace splatpose::pipeline
