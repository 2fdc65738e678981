#pragma once
// Where detect and localize refine a localisation photometrically (pose/refiner.hpp), and
// what a refined localisation says.
#include <cstdint>
#include <filesystem>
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

// The size the view bank's views are rendered at: `refiner`'s coarsest pyramid level, where
// the starts race.
std::pair<int, int> bank_render_size(const Intrinsics& camera, const pose::PoseRefiner& refiner);

// The view bank refinement against a model starts from (pose/view_bank.hpp): the
// references' poses orbited about `refiner`'s centre, rendered at its coarsest pyramid
// level.
pose::ViewBank make_view_bank(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                              const pose::PoseRefiner& refiner, const std::vector<Pose>& references,
                              const pose::ViewBankOptions& options = {});

// Refines `l` against `query` (RGB at `camera`'s aspect): status "refined" where a pose
// with a lower photometric loss was found, the reason in message; the time in
// photometric_ms, added to ms.
void refine_localization(sfm::Localization& l, pose::PoseRefiner& refiner, render::Renderer& renderer,
                         const render::DeviceModel& model, const Intrinsics& camera, const Image& query,
                         const RefineStarts& starts = {});

// Refinement against one trained model, as detect and localize run it: the refiner, the
// model's loss limit (model.json's pose_refinement.loss_limit) and the view bank, read from
// the model folder (view_bank_path) or rendered where a query first needs refinement, its
// one-off time counted to that query. Where the bank cannot be had (or there are no
// references) the refinement starts from the localisation's retrieved poses alone.
class ModelRefinement {
 public:
  // `model_dir`: the folder `gaussians` were read from, where the bank is kept; empty: no
  // bank file. The bank's key hashes `gaussians` themselves (not the file, which a retrain
  // may replace while a service runs), the references, the camera, the sizes, the tool's
  // version and the bank's revision, so a bank of another model is never used. With
  // `store_bank`, a bank rendered here is written there.
  ModelRefinement(const gpu::Context& ctx, const splat::GaussianModel& gaussians, std::vector<Pose> references,
                  std::optional<double> loss_limit, std::filesystem::path model_dir = {}, bool store_bank = false);

  // refine_localization() from the localisation's poses and the bank's.
  void refine(sfm::Localization& l, render::Renderer& renderer, const render::DeviceModel& model,
              const Intrinsics& camera, const Image& query);

  pose::PoseRefiner& refiner() { return refiner_; }
  // The bank: read or rendered on the first call (refine() makes it); null where it could
  // not be had.
  const pose::ViewBank* view_bank(render::Renderer& renderer, const render::DeviceModel& model,
                                  const Intrinsics& camera);
  const pose::ViewBank* bank() const { return bank_ ? &*bank_ : nullptr; }
  // Whether that bank was read from the model folder rather than rendered.
  bool bank_was_read() const { return bank_read_; }
  // The bank's one-off time counted to the last refine(): all of it the first time, 0 after.
  double last_bank_ms() const { return last_bank_ms_; }

 private:
  // Reads or renders the bank (bank_ stays empty where neither works).
  void prepare_bank(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera);
  // What the bank is made from: the model, the references, the camera and the sizes.
  std::string bank_key(const Intrinsics& camera) const;

  pose::PoseRefiner refiner_;
  std::vector<Pose> references_;
  std::optional<double> loss_limit_;
  std::filesystem::path model_dir_;
  std::uint64_t model_digest_ = 0;  // hash64 of the Gaussians
  bool store_bank_ = false;
  std::optional<pose::ViewBank> bank_;
  bool bank_tried_ = false, bank_read_ = false;
  double unbilled_ms_ = 0;  // the time reading or rendering the bank took, not yet counted to a query
  double last_bank_ms_ = 0;
};

}  // namespace splatpose::pipeline
