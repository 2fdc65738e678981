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
#include "cli/pipeline/results_json.hpp"
#include "scoring/metrics/report.hpp"

namespace splatpose::cli {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

void add_detect_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  struct Opts {
    std::string model, out;
    std::vector<std::string> images;
    pipeline::DetectorOptions detector;
    std::string weights;
    bool fail_on_anomaly = false, json_summary = false, report = false;
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("detect", "Localise, render and score query images");
  cmd->add_option("--model", o->model, "model directory written by train")->required();
  cmd->add_option("--images", o->images, "image files or directories (every PNG, JPEG or TIFF below them)")->required();
  cmd->add_option("--out", o->out, "output directory: results.json, maps/, heatmaps/, overlays/, masks/, renders/")->required();
  cmd->add_option("--threshold", o->detector.threshold,
                  "raw anomaly-map threshold; pred_score maps it to 0.5 (default: the model's, from held-out views)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--localizer", o->detector.localizer.method, "inprocess (default) or colmap")
      ->check(CLI::IsMember({"inprocess", "colmap"}));
  add_refine_option(cmd, o->detector.refine);
  cmd->add_option("--top-k", o->detector.localizer.retrieval_top_k, "references retrieved per query")->check(CLI::Range(1, 1000));
  cmd->add_option("--ransac-px", o->detector.localizer.ransac_px, "PnP RANSAC threshold in px")->check(CLI::PositiveNumber);
  cmd->add_option("--weights", o->weights, "CNN weights file (default: mobilenet_v2.safetensors in $SPLATPOSE_WEIGHTS_DIR, the XDG data folder, share/splatpose, or the source tree; see --version)");
  cmd->add_flag("--fail-on-anomaly", o->fail_on_anomaly,
                "exit 3 when an image is anomalous (an image that could not be scored exits 1 first)");
  cmd->add_flag("--json", o->json_summary, "print the summary as one JSON line on stdout");
  cmd->add_flag("--report", o->report, "also write DIR/report.html: counts, score histogram, every image's panel by score");
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      std::vector<fs::path> files;
      std::vector<std::string> names;
      collect_images(o->images, files, names);
      o->detector.weights = o->weights;
      gpu::Context ctx(global.context_options());
      pipeline::Detector detector(ctx, o->model, o->detector);
      const std::optional<pipeline::ScoreScale> scale = detector.scale();
      if (!scale) spdlog::warn("no threshold (model has none and --threshold not given): no labels or masks");
      remove_stale_temporaries(o->out, /*recursive=*/true);
      // results.json is rewritten after every image ("complete": false until the last), so
      // a run that stops part way (Ctrl-C, a full disk, kill -9) keeps what it computed.
      const fs::path results_path = fs::path(o->out) / "results.json";
      json images = json::array();
      auto write_results = [&](bool complete) {
        json results = {{"model", fs::absolute(o->model).string()},
                        {"threshold", scale ? json(scale->threshold) : json(nullptr)}};
        if (scale)
          results["score_normalization"] = {{"threshold", scale->threshold},
                                            {"span", scale->span},
                                            {"pred_score", "clamp(0.5 + (raw_score - threshold) / span, 0, 1)"}};
        results["complete"] = complete;
        results["images"] = images;
        write_text_atomically(results_path, json_text(results));
      };
      int anomalous = 0, failed = 0;
      metrics::BatchReport report{fs::absolute(o->model).string(), scale ? 0.5 : NAN, {}};
      for (std::size_t i = 0; i < files.size(); ++i) {
        pipeline::Detection d = detector.detect_one(files[i], names[i]);
        const pipeline::DetectionFiles written = pipeline::write_detection_images(o->out, d, scale);
        const json j = pipeline::detection_json(d, scale, written, o->out);
        metrics::BatchImage& b = report.images.emplace_back();
        b.name = d.name;
        b.error = d.error;
        if (d.scored) b.score = scale ? scale->pred_score(d.map.score) : d.map.score;
        if (d.scored) b.raw = d.map.score;
        if (d.scored && scale) b.anomalous = scale->anomalous(d.map.score);
        if (!written.panel.empty()) b.panel_png = fs::relative(written.panel, o->out);
        anomalous += d.scored && scale && scale->anomalous(d.map.score);
        failed += !d.scored;
        images.push_back(j);
        write_results(i + 1 == files.size());
        if (!global.quiet)
          spdlog::info("{}: {} ({}, {:.0f} ms)", d.name,
                       !d.scored ? "not scored"
                       : scale   ? fmt::format("pred_score {:.3f}{}", scale->pred_score(d.map.score),
                                               scale->anomalous(d.map.score) ? ", anomalous" : "")
                                 : fmt::format("raw score {:.4g}", d.map.score),
                       d.pose.status, d.total_ms);
      }
      if (files.empty()) write_results(true);
      if (o->report) metrics::write_batch_report_html(fs::path(o->out) / "report.html", report);
      if (o->json_summary) {
        const json summary = {{"images", files.size()}, {"anomalous", anomalous}, {"not_scored", failed},
                              {"results", fs::absolute(results_path).string()}};
        std::cout << json_text(summary, -1);
      } else {
        std::cout << "detect: " << files.size() << " images, " << anomalous << " anomalous, " << failed
                  << " not scored\n  results: " << results_path.string() << "\n";
        if (o->report) std::cout << "  report:  " << (fs::path(o->out) / "report.html").string() << "\n";
      }
      if (failed > 0) {
        spdlog::error("{} of {} images could not be scored (their errors are in {})", failed, files.size(),
                      results_path.string());
        return 1;
      }
      return o->fail_on_anomaly && anomalous > 0 ? 3 : 0;
    };
  });
}

}  // namespace splatpose::cli
