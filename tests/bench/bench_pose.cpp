// Photometric pose refinement on a trained object: for each query, the in-process
// localisation, then refinement (engine/pose/refiner.hpp) from its pose and the retrieved
// references' as detect runs it, against the true poses of OBJ/ground_truth/query_poses.json.
// Prints per query the errors before and after, the losses at the result and at the true
// pose (a result with a lower loss than the truth is the model's ambiguity, not the
// optimiser's), how far from the truth the nearest of the retrieved references' and of the
// virtual views' poses it was given lay (and its rank), and a summary.
//   bench_pose OBJ MODEL [--queries N] [--mode auto|always] [--starts N] [--race N] [--finalists N] [--iterations N]
//              [--start-iterations N] [--rotation-step R] [--translation-step T] [--max-side PX]
//              [--coarse-side PX] [--patience N] [--margin M | --loss-limit L]
//              [--no-bank | --bank-first N] [--bank-second N] [--spacing DEG] [--reach R] [--thumb PX]
//              [--only NAME-PART]...
// The second round's loss limit is model.json's pose_refinement.loss_limit, or the margin
// (default the pipeline's) times the worst fit of the model's held-out views at their
// known poses, computed here for models that predate it; --margin 0 turns it off.
#include <algorithm>
#include <cstdio>
#include <map>
#include <string>
#include <vector>

#include "cli/pipeline/model_dir.hpp"
#include "cli/pipeline/pose_refinement.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/madsim.hpp"
#include "engine/dataset/transforms.hpp"
#include "engine/splat/ply.hpp"

namespace fs = std::filesystem;
using namespace splatpose;

static double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  std::vector<std::string> pos;
  pose::RefineOptions ro;
  int max_queries = 1 << 30;
  pipeline::RefineStarts starts;
  pose::ViewBankOptions bo;
  bool use_bank = true;
  std::optional<double> margin, loss_limit;
  std::vector<std::string> only;  // substrings of the query names to keep
  std::string mode_name = "auto";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&] { return i + 1 < argc ? std::string(argv[++i]) : throw Error(a + " needs a value"); };
    if (a == "--queries") max_queries = std::stoi(next());
    else if (a == "--mode") mode_name = next();
    else if (a == "--starts") starts.first_round = std::stoul(next());
    else if (a == "--race") ro.race = std::stoi(next());
    else if (a == "--finalists") ro.finalists = std::stoi(next());
    else if (a == "--margin") margin = std::stod(next());
    else if (a == "--loss-limit") loss_limit = std::stod(next());
    else if (a == "--iterations") ro.iterations = std::stoi(next());
    else if (a == "--start-iterations") ro.start_iterations = std::stoi(next());
    else if (a == "--rotation-step") ro.rotation_step = std::stod(next());
    else if (a == "--translation-step") ro.translation_step = std::stod(next());
    else if (a == "--max-side") ro.max_side = std::stoi(next());
    else if (a == "--coarse-side") ro.coarse_side = std::stoi(next());
    else if (a == "--patience") ro.patience = std::stoi(next());
    else if (a == "--bank-first") starts.bank_first = std::stoul(next());
    else if (a == "--bank-second") starts.bank_second = std::stoul(next());
    else if (a == "--spacing") bo.spacing_deg = std::stod(next());
    else if (a == "--reach") bo.reach = std::stod(next());
    else if (a == "--thumb") bo.thumb_side = std::stoi(next());
    else if (a == "--no-bank") use_bank = false;
    else if (a == "--only") only.push_back(next());
    else pos.push_back(a);
  }
  if (pos.size() != 2) {
    std::fprintf(stderr, "usage: bench_pose OBJ MODEL [options]\n");
    return 2;
  }
  try {
    const fs::path obj_dir = pos[0], model_dir = pos[1];
    const auto mode = pipeline::parse_refine_mode(mode_name);
    if (!mode) throw Error("--mode: auto, always or never");
    const pipeline::ModelInfo info = pipeline::read_model_info(model_dir);
    MadSimObject object = open_madsim(obj_dir);
    std::map<std::string, Pose> truth;
    for (const TransformsFrame& f : read_transforms(obj_dir / "ground_truth" / "query_poses.json").frames)
      truth[f.file_path] = f.pose();
    if (!only.empty())
      std::erase_if(object.queries, [&](const QueryImage& q) {
        auto in = [&](const std::string& o) { return q.name.find(o) != std::string::npos; };
        return std::none_of(only.begin(), only.end(), in);
      });
    if (int(object.queries.size()) > max_queries) {
      std::vector<QueryImage> some;
      const double step = double(object.queries.size()) / max_queries;
      for (int i = 0; i < max_queries; ++i) some.push_back(object.queries[std::size_t(i * step)]);
      object.queries = some;
    }
    gpu::Context ctx;
    const splat::GaussianModel gaussians = splat::read_ply(pipeline::point_cloud_path(model_dir));
    render::DeviceModel model(ctx);
    model.upload(gaussians);
    render::Renderer renderer(ctx);
    pose::PoseRefiner refiner(ctx, gaussians, ro);
    const sfm::Localizer localizer(model_dir / "sparse");
    std::printf("%s: %zu queries, model %zu Gaussians at %dx%d, pyramid", obj_dir.c_str(), object.queries.size(),
                gaussians.size(), info.camera.width, info.camera.height);
    for (const auto& [w, h] : pose::pyramid_levels(info.camera, ro)) std::printf(" %dx%d", w, h);
    std::vector<double> holdout = info.holdout_pose_losses;
    if (holdout.empty()) {
      for (const ReferenceView& v : object.references)
        if (std::find(info.holdout_references.begin(), info.holdout_references.end(), v.name) !=
            info.holdout_references.end())
          holdout.push_back(refiner.fit_loss(renderer, model, info.camera,
                                             resize_image(load_rgb(object, v.image_path), info.camera.width,
                                                          info.camera.height),
                                             v.cam_from_world));
    }
    std::printf("\nheld-out views' loss at their known poses:");
    for (double h : holdout) std::printf(" %.4f", h);
    starts.loss_limit = loss_limit ? loss_limit
                        : margin   ? (*margin > 0 ? pipeline::pose_loss_limit(holdout, *margin) : std::nullopt)
                        : info.pose_loss_limit ? info.pose_loss_limit
                                               : pipeline::pose_loss_limit(holdout);
    if (starts.loss_limit) std::printf("; second round above loss %.4f", *starts.loss_limit);
    std::optional<pose::ViewBank> bank;
    if (use_bank) {
      bank.emplace(pipeline::make_view_bank(renderer, model, info.camera, refiner, localizer.reference_poses(), bo));
      starts.bank = &*bank;
      std::printf("\nview bank: %zu virtual views in %.0f ms", bank->size(), bank->build_ms());
    }
    std::printf("\n%-22s %-8s %9s %9s %9s %9s %8s %8s %7s %13s %13s\n", "query", "status", "rot0 deg", "ctr0 %", "rot deg",
                "ctr %", "loss", "at true", "ms", "nearest ret", "nearest bank");
    std::vector<double> rot0, rot1, ctr0, ctr1, ms;
    int within0 = 0, within1 = 0, refined = 0;
    for (const QueryImage& q : object.queries) {
      const Pose& t = truth.at(q.name);
      const Image rgb = load_rgb(object, q.image_path);
      sfm::Localization l = localizer.localize(rgb);
      auto errors = [&](const Pose& p) {
        return std::pair{rotation_error_deg(p, t), centre_error_pct(p, t)};
      };
      const auto [r0, c0] = errors(l.cam_from_world);
      // The retrieved reference closest to the truth: how good a start retrieval offered.
      double nearest_deg = 1e9;
      std::size_t nearest_rank = 0;
      for (std::size_t k = 0; k < l.retrieved.size(); ++k)
        if (const double d = rotation_error_deg(l.retrieved[k], t); d < nearest_deg) nearest_deg = d, nearest_rank = k + 1;
      const Image query = resize_image(rgb, info.camera.width, info.camera.height);
      // And the closest among the virtual views the refinement is given.
      double bank_deg = -1;
      std::size_t bank_rank = 0;
      if (bank) {
        bank_deg = 1e9;
        const auto views = bank->nearest(query, starts.bank_first + starts.bank_second);
        for (std::size_t k = 0; k < views.size(); ++k)
          if (const double d = rotation_error_deg(views[k], t); d < bank_deg) bank_deg = d, bank_rank = k + 1;
      }
      double loss = 0, at_true = 0;
      if (pipeline::wants_refinement(l, *mode)) {
        pipeline::refine_localization(l, refiner, renderer, model, info.camera, query, starts);
        ms.push_back(l.photometric_ms);
        loss = refiner.fit_loss(renderer, model, info.camera, query, l.cam_from_world);
        at_true = refiner.fit_loss(renderer, model, info.camera, query, t);
        refined += l.status == "refined";
      }
      const auto [r1, c1] = errors(l.cam_from_world);
      rot0.push_back(r0), ctr0.push_back(c0), rot1.push_back(r1), ctr1.push_back(c1);
      within0 += r0 <= 2 && c0 <= 2;
      within1 += r1 <= 2 && c1 <= 2;
      std::printf("%-22s %-8s %9.3f %9.3f %9.3f %9.3f %8.4f %8.4f %7.0f %6.1f (#%2zu) %6.1f (#%2zu)\n",
                  q.name.c_str(), l.status.c_str(), r0, c0, r1, c1, loss, at_true, l.photometric_ms, nearest_deg,
                  nearest_rank, bank_deg, bank_rank);
    }
    const double n = double(object.queries.size());
    std::printf("before: %.1f %% within 2 deg / 2 %%, median %.3f deg, %.3f %%\n", 100 * within0 / n, median(rot0),
                median(ctr0));
    std::printf("after:  %.1f %% within 2 deg / 2 %%, median %.3f deg, %.3f %%; %d refined, %.0f ms median where run\n",
                100 * within1 / n, median(rot1), median(ctr1), refined, median(ms));
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_pose: %s\n", e.what());
    return 1;
  }
}
