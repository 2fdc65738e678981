// splatpose localize: the pose of each query image against a trained model's sparse model.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <iostream>
#include <memory>
#include <optional>

#include "cli/verbs.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/distortion.hpp"
#include "engine/dataset/image.hpp"
#include "cli/pipeline/model_dir.hpp"
#include "cli/pipeline/pose_refinement.hpp"
#include "engine/render/device_model.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/ply.hpp"
#include "cli/pipeline/results_json.hpp"
#include "sfm/localizer.hpp"

namespace splatpose::cli {

namespace fs = std::filesystem;

static bool holds_3dgs_model(const fs::path& model) {
  return fs::exists(pipeline::point_cloud_path(model)) && fs::exists(pipeline::model_json_path(model));
}

// Photometric refinement where `mode` asks for it, against the model's 3DGS render: the
// device is opened only when a query needs it. A bare sparse directory has no 3DGS model.
static void refine_localizations(const fs::path& model, pipeline::RefineMode mode, const GlobalOptions& global,
                                 const std::vector<fs::path>& paths, const Distortion& distortion,
                                 std::vector<sfm::Localization>& results) {
  std::vector<std::size_t> todo;
  for (std::size_t i = 0; i < results.size(); ++i)
    if (pipeline::wants_refinement(results[i], mode)) todo.push_back(i);
  if (todo.empty()) return;
  const bool asked = mode == pipeline::RefineMode::always;
  if (!holds_3dgs_model(model)) {
    spdlog::debug("localize: {} holds no 3DGS model; poses are not refined", model.string());
    return;
  }
  std::unique_ptr<gpu::Context> ctx;
  try {
    ctx = std::make_unique<gpu::Context>(global.context_options());
  } catch (const Error& e) {
    if (asked) throw;
    spdlog::warn("localize: no device for photometric refinement ({}); {} poses left as they are", e.what(), todo.size());
    return;
  }
  const pipeline::ModelInfo info = pipeline::read_model_info(model);
  const splat::GaussianModel gaussians = splat::read_ply(pipeline::point_cloud_path(model));
  render::DeviceModel device_model(*ctx);
  device_model.upload(gaussians);
  render::Renderer renderer(*ctx);
  std::vector<Pose> references;  // without them the refinement starts from the retrieved poses alone
  try {
    references = sfm::Localizer(pipeline::sparse_dir(model)).reference_poses();
  } catch (const Error& e) {
    spdlog::warn("localize: no virtual views for photometric refinement ({})", e.what());
  }
  pipeline::ModelRefinement refinement(*ctx, gaussians, std::move(references), info.pose_loss_limit, model);
  for (std::size_t i : todo) {
    try {
      Image query = pinhole_image(to_rgb_over(read_image(paths[i])), info.camera, distortion);
      refinement.refine(results[i], renderer, device_model, info.camera, query);
    } catch (const Error& e) {
      spdlog::warn("{}: not refined: {}", paths[i].string(), e.what());
    }
  }
}

void add_localize_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  struct Opts {
    std::string model, out, localizer = "inprocess";
    std::vector<std::string> images;
    int top_k = 15;
    double ransac_px = 12.0;
    pipeline::RefineMode refine = pipeline::RefineMode::automatic;
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("localize", "Estimate each query image's pose against a trained model");
  cmd->add_option("--model", o->model, "model directory (its sparse/ SfM model is used) or a sparse directory")
      ->required();
  cmd->add_option("--images", o->images, "image files or directories (every PNG, JPEG or TIFF below them)")->required();
  cmd->add_option("--out", o->out, "poses.json to write")->required();
  cmd->add_option("--localizer", o->localizer, "inprocess (real-time, default) or colmap (batch image_registrator)")
      ->check(CLI::IsMember({"inprocess", "colmap"}));
  cmd->add_option("--top-k", o->top_k, "references retrieved per query")->check(CLI::Range(1, 1000));
  cmd->add_option("--ransac-px", o->ransac_px, "PnP RANSAC threshold in px")->check(CLI::Range(0.5, 100.0));
  add_refine_option(cmd, o->refine);
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      const fs::path model(o->model);
      if (o->refine == pipeline::RefineMode::always && !holds_3dgs_model(model))
        fail_file(model, "is not a model directory (no point_cloud.ply and model.json): --refine always renders the model");
      const fs::path sparse = fs::exists(model / "references.bin") ? model : model / "sparse";
      std::vector<fs::path> paths;
      std::vector<std::string> relative_names;  // poses.json names the paths as given
      collect_images(o->images, paths, relative_names);
      sfm::LocalizerOptions lo;
      lo.retrieval_top_k = o->top_k;
      lo.ransac_px = o->ransac_px;
      lo.method = o->localizer;
      // A model directory says whether its camera has lens distortion; the queries are
      // undistorted as its references were. A bare sparse directory is a pinhole camera.
      Distortion distortion;
      if (fs::exists(pipeline::model_json_path(model))) distortion = pipeline::read_model_info(model).distortion;
      std::vector<sfm::Localization> results;
      if (o->localizer == "colmap" && distortion.any())
        throw Error("--localizer colmap hands COLMAP the image files as they are, and this model's camera has lens "
                    "distortion: localise in process (the default)");
      if (o->localizer == "colmap") {
        results = sfm::localize_with_colmap(sparse, paths, lo);
      } else {
        const sfm::Localizer localizer(sparse, lo);
        for (const fs::path& p : paths) {
          sfm::Localization l;
          try {
            l = localizer.localize(pinhole_image(to_rgb_over(read_image(p)), localizer.intrinsics(), distortion));
          } catch (const Error& e) {
            l.status = "failed";
            l.message = e.what();
          }
          spdlog::debug("localize: {}: {} ({} inliers, {:.1f} ms) {}", p.string(), l.status, l.inliers, l.ms, l.message);
          results.push_back(std::move(l));
        }
      }
      refine_localizations(model, o->refine, global, paths, distortion, results);
      std::vector<std::string> names;
      for (const fs::path& p : paths) names.push_back(p.string());
      pipeline::write_poses_json(o->out, names, results);
      int pnp = 0, refined = 0, fallback = 0, failed = 0;
      std::vector<double> ms;
      for (const sfm::Localization& l : results) {
        pnp += l.status == "pnp";
        refined += l.status == "refined";
        fallback += l.status == "fallback";
        failed += l.status == "failed";
        ms.push_back(l.ms);
      }
      std::nth_element(ms.begin(), ms.begin() + ms.size() / 2, ms.end());
      if (!global.quiet)
        std::cout << "localize (" << o->localizer << "): " << results.size() << " images, " << pnp << " pnp, "
                  << refined << " refined, " << fallback << " fallback, " << failed << " failed, median " << ms[ms.size() / 2] << " ms -> "
                  << o->out << "\n";
      return 0;
    };
  });
}

}  // namespace splatpose::cli
