// splatpose detect: localise, render, score each image (pipeline/detector.hpp).
#include <spdlog/spdlog.h>

#include <cmath>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>

#include "cli/verbs.hpp"
#include "engine/core/atomic_file.hpp"
#include "engine/core/json_text.hpp"
#include "cli/pipeline/detector.hpp"

namespace splatpose::cli {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

static void add_detect_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  struct Opts {
    std::string model, out;
    std::vector<std::string> images;
    pipeline::DetectorOptions detector;
    std::string weights;
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("detect", "Localise, render and score query images");
  cmd->add_option("--model", o->model, "model directory written by train")->required();
  cmd->add_option("--images", o->images, "image files or directories (every PNG, JPEG or TIFF below them)")->required();
  cmd->add_option("--out", o->out, "output directory: results.json, heatmaps/, overlays/, masks/, renders/")->required();
  cmd->add_option("--threshold", o->detector.threshold, "raw anomaly-map threshold (default: the model's, from held-out views)");
  cmd->add_option("--localizer", o->detector.localizer.method, "inprocess (default) or colmap")
      ->check(CLI::IsMember({"inprocess", "colmap"}));
  cmd->add_option("--top-k", o->detector.localizer.retrieval_top_k, "references retrieved per query")->check(CLI::Range(1, 1000));
  cmd->add_option("--ransac-px", o->detector.localizer.ransac_px, "PnP RANSAC threshold in px")->check(CLI::PositiveNumber);
  cmd->add_option("--weights", o->weights, "CNN weights file (default: mobilenet_v2.safetensors in $SPLATPOSE_WEIGHTS_DIR, the XDG data folder, share/splatpose, or the source tree; see --version)");
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      std::vector<fs::path> files;
      std::vector<std::string> names;
      collect_images(o->images, files, names);
      o->detector.weights = o->weights;
      gpu::Context ctx(global.context_options());
      pipeline::Detector detector(ctx, o->model, o->detector);
      const std::optional<double> threshold = detector.threshold();
      if (!threshold) spdlog::warn("no threshold (model has none and --threshold not given): no labels or masks");
      remove_stale_temporaries(o->out, /*recursive=*/true);
      // results.json is rewritten after every image ("complete": false until the last), so
      // a run that stops part way (Ctrl-C, a full disk, kill -9) keeps what it computed.
      const fs::path results_path = fs::path(o->out) / "results.json";
      json images = json::array();
      auto write_results = [&](bool complete) {
        const json results = {{"model", fs::absolute(o->model).string()},
                              {"threshold", threshold ? json(*threshold) : json(nullptr)},
                              {"complete", complete},
                              {"images", images}};
        write_text_atomically(results_path, json_text(results));
      };
      int anomalous = 0, failed = 0;
      for (std::size_t i = 0; i < files.size(); ++i) {
        pipeline::Detection d = detector.detect_one(files[i], names[i]);
        const pipeline::DetectionFiles written = pipeline::write_detection_images(o->out, d, threshold);
        json j = {{"name", d.name}};
        if (d.scored) {
          j["score"] = d.map.score;
          if (threshold) {
            j["label"] = d.map.score > *threshold ? "anomalous" : "good";
            anomalous += d.map.score > *threshold;
          } else {
            j["label"] = nullptr;
          }
        } else {
          j["score"] = nullptr;
          j["label"] = nullptr;
          j["error"] = d.error;
          ++failed;
        }
        j["pose"] = sfm::localization_json(d.pose);
        j["ms"] = {{"localize", d.localize_ms}, {"render", d.render_ms}, {"score", d.score_ms}, {"total", d.total_ms}};
        json f = json::object();
        auto put = [&](const char* key, const fs::path& p) {
          if (!p.empty()) f[key] = fs::relative(p, o->out).generic_string();
        };
        put("heatmap", written.heatmap);
        put("overlay", written.overlay);
        put("mask", written.mask);
        put("render", written.render);
        j["files"] = f;
        images.push_back(j);
        write_results(i + 1 == files.size());
        if (!global.quiet)
          spdlog::info("{}: {} score {} ({}, {:.0f} ms)", d.name, d.scored ? "" : "not scored,",
                       d.scored ? fmt::format("{:.4g}", d.map.score) : std::string("-"), d.pose.status, d.total_ms);
      }
      if (files.empty()) write_results(true);
      std::cout << "detect: " << files.size() << " images, " << anomalous << " anomalous, " << failed
                << " not scored\n  results: " << results_path.string() << "\n";
      return 0;
    };
  });
}

static const VerbRegistration registration{"detect", add_detect_verb};

}  // namespace splatpose::cli
