#include "cli/pipeline/pose_refinement.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cstdio>

#include "cli/pipeline/model_dir.hpp"
#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/core/hash64.hpp"
#include "engine/core/sha256.hpp"
#include "engine/core/stopwatch.hpp"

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

std::pair<int, int> bank_render_size(const Intrinsics& camera, const pose::PoseRefiner& refiner) {
  return pose::pyramid_levels(camera, refiner.options()).front();
}

pose::ViewBank make_view_bank(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                              const pose::PoseRefiner& refiner, const std::vector<Pose>& references,
                              const pose::ViewBankOptions& options) {
  return pose::ViewBank(renderer, model, camera, bank_render_size(camera, refiner), references,
                        refiner.centre(), options);
}

// hash64 of every array of the Gaussians, as they are in memory.
static std::uint64_t model_digest(const splat::GaussianModel& g) {
  std::uint64_t h = hash64(std::to_string(g.sh_degree));
  for (const std::vector<float>* a : {&g.positions, &g.log_scales, &g.rotations, &g.opacity_logits, &g.sh_dc, &g.sh_rest})
    h = hash64({reinterpret_cast<const char*>(a->data()), a->size() * sizeof(float)}, h);
  return h;
}

ModelRefinement::ModelRefinement(const gpu::Context& ctx, const splat::GaussianModel& gaussians,
                                 std::vector<Pose> references, std::optional<double> loss_limit,
                                 std::filesystem::path model_dir, bool store_bank)
    : refiner_(ctx, gaussians),
      references_(std::move(references)),
      loss_limit_(loss_limit),
      model_dir_(std::move(model_dir)),
      model_digest_(model_dir_.empty() ? 0 : model_digest(gaussians)),
      store_bank_(store_bank) {}

// What a bank holds beyond its inputs: how the views are chosen, rendered and reduced to
// thumbnails. Raise it with any change to virtual_view_poses, view_thumbnail or the
// renderer's image, so that banks of an older build (of the same version) are not used.
constexpr int kViewBankRevision = 1;

std::string ModelRefinement::bank_key(const Intrinsics& camera) const {
  const auto [w, h] = bank_render_size(camera, refiner_);
  const pose::ViewBankOptions o;
  char line[400];
  std::snprintf(line, sizeof line,
                "splatpose %s view bank revision %d\nGaussians %016llx\ncamera %d %d %.17g %.17g %.17g %.17g "
                "render %d %d spacing %.17g reach %.17g thumb %d",
                SPLATPOSE_VERSION, kViewBankRevision, static_cast<unsigned long long>(model_digest_), camera.width,
                camera.height, camera.fx, camera.fy, camera.cx, camera.cy, w, h, o.spacing_deg, o.reach, o.thumb_side);
  std::string key = line;
  for (const Pose& p : references_) {
    key += "\nreference";
    for (double v : {p.R(0, 0), p.R(0, 1), p.R(0, 2), p.R(1, 0), p.R(1, 1), p.R(1, 2), p.R(2, 0), p.R(2, 1), p.R(2, 2),
                     p.t(0), p.t(1), p.t(2)}) {
      std::snprintf(line, sizeof line, " %.17g", v);
      key += line;
    }
  }
  return sha256_hex(key);
}

void ModelRefinement::prepare_bank(render::Renderer& renderer, const render::DeviceModel& model,
                                   const Intrinsics& camera) {
  if (references_.empty()) return;
  namespace fs = std::filesystem;
  const fs::path file = model_dir_.empty() ? fs::path() : view_bank_path(model_dir_);
  std::error_code ec;
  const bool exists = !file.empty() && fs::exists(file, ec);
  const std::string key = exists || (store_bank_ && !file.empty()) ? bank_key(camera) : std::string();
  const std::pair<int, int> render_size = bank_render_size(camera, refiner_);
  if (exists) {
    // A bank is a few MB; anything far larger is not one, and is not read into memory.
    constexpr std::uintmax_t kMaxBankBytes = std::uintmax_t(1) << 28;
    std::string why;
    try {
      const std::uintmax_t size = fs::file_size(file);
      if (size > kMaxBankBytes)
        why = "too large to be a view bank (" + std::to_string(size) + " bytes)";
      else
        bank_ = pose::ViewBank::from_bytes(read_text_file(file), key, render_size, pose::ViewBankOptions{}, why);
    } catch (const std::exception& e) {
      why = e.what();
    }
    if (bank_) {
      bank_read_ = true;
      spdlog::debug("pose refinement: {} virtual views read from {}", bank_->size(), file.string());
      return;
    }
    spdlog::warn("{}: {}; rendering the virtual views again", file.string(), why);
  }
  try {
    bank_.emplace(make_view_bank(renderer, model, camera, refiner_, references_));
  } catch (const std::exception& e) {
    bank_.reset();
    spdlog::warn("pose refinement: no virtual views to start from ({}); starting from the retrieved poses", e.what());
    return;
  }
  spdlog::debug("pose refinement: {} virtual views rendered in {:.0f} ms", bank_->size(), bank_->build_ms());
  if (store_bank_ && !file.empty()) {
    try {
      write_text_atomically(file, bank_->to_bytes(key));
    } catch (const std::exception& e) {
      spdlog::warn("{}: not written ({}); detect will render the virtual views again", file.string(), e.what());
    }
  }
}

const pose::ViewBank* ModelRefinement::view_bank(render::Renderer& renderer, const render::DeviceModel& model,
                                                  const Intrinsics& camera) {
  if (!bank_tried_) {
    bank_tried_ = true;
    const auto t0 = Clock::now();
    prepare_bank(renderer, model, camera);
    unbilled_ms_ = ms_since(t0);
  }
  return bank();
}

void ModelRefinement::refine(sfm::Localization& l, render::Renderer& renderer, const render::DeviceModel& model,
                             const Intrinsics& camera, const Image& query) {
  const pose::ViewBank* bank = view_bank(renderer, model, camera);
  refine_localization(l, refiner_, renderer, model, camera, query, {.loss_limit = loss_limit_, .bank = bank});
  l.photometric_ms += unbilled_ms_;
  l.ms += unbilled_ms_;
  last_bank_ms_ = unbilled_ms_;
  unbilled_ms_ = 0;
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
