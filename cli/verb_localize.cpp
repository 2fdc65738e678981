// splatpose localize: the pose of each query image against a trained model's sparse model.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <iostream>
#include <memory>

#include "cli/verbs.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/distortion.hpp"
#include "engine/dataset/image.hpp"
#include "cli/pipeline/model_dir.hpp"
#include "cli/pipeline/results_json.hpp"
#include "sfm/localizer.hpp"

namespace splatpose::cli {

namespace fs = std::filesystem;

void add_localize_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  struct Opts {
    std::string model, out, localizer = "inprocess";
    std::vector<std::string> images;
    int top_k = 15;
    double ransac_px = 12.0;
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
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      const fs::path model(o->model);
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
      std::vector<std::string> names;
      for (const fs::path& p : paths) names.push_back(p.string());
      pipeline::write_poses_json(o->out, names, results);
      int pnp = 0, fallback = 0, failed = 0;
      std::vector<double> ms;
      for (const sfm::Localization& l : results) {
        pnp += l.status == "pnp";
        fallback += l.status == "fallback";
        failed += l.status == "failed";
        ms.push_back(l.ms);
      }
      std::nth_element(ms.begin(), ms.begin() + ms.size() / 2, ms.end());
      if (!global.quiet)
        std::cout << "localize (" << o->localizer << "): " << results.size() << " images, " << pnp << " pnp, "
                  << fallback << " fallback, " << failed << " failed, median " << ms[ms.size() / 2] << " ms -> "
                  << o->out << "\n";
      return 0;
    };
  });
}

}  // namespace splatpose::cli
