// splatpose eval: detect over OBJ/test and the metrics (pipeline/evaluate.hpp).
#include <cmath>
#include <iostream>
#include <memory>

#include <nlohmann/json.hpp>

#include "cli/verbs.hpp"
#include "engine/core/json_text.hpp"
#include "engine/core/error.hpp"
#include "cli/pipeline/evaluate.hpp"

namespace splatpose::cli {

namespace fs = std::filesystem;

void add_eval_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  struct Opts {
    std::string data, model, out, weights, poses, against;
    pipeline::EvalOptions eval;
    bool json_summary = false;
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("eval", "Detect over OBJ/test; image AUROC, pixel AUROC, AUPRO (or a folder of objects)");
  cmd->add_option("--data", o->data, "object (or a folder of objects)")->required();
  cmd->add_option("--model", o->model, "model directory (or a folder with one model per object)")->required();
  cmd->add_option("--out", o->out, "output directory: metrics.json, scores.csv, maps/, report.html")->required();
  cmd->add_option("--limit-per-type", o->eval.limit_per_type, "only the first N queries of each type")->check(CLI::PositiveNumber);
  cmd->add_option("--localizer", o->eval.detector.localizer.method, "inprocess (default) or colmap")
      ->check(CLI::IsMember({"inprocess", "colmap"}));
  add_refine_option(cmd, o->eval.detector.refine);
  cmd->add_option("--threshold", o->eval.detector.threshold, "raw anomaly-map threshold; pred_score maps it to 0.5 (default: the model's)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--poses", o->poses,
                  "score at these poses instead of localising (a transforms.json, e.g. OBJ/ground_truth/query_poses.json)");
  cmd->add_option("--against", o->against,
                  "score each query against DIR/<name> instead of a render (e.g. OBJ/ground_truth/clean from "
                  "synth --clean-twins): the oracle without the model's error")
      ->check(CLI::ExistingDirectory);
  cmd->add_option("--weights", o->weights, "CNN weights file (default: mobilenet_v2.safetensors in $SPLATPOSE_WEIGHTS_DIR, the XDG data folder, share/splatpose, or the source tree; see --version)");
  cmd->add_flag("--json", o->json_summary, "print the summary as one JSON line on stdout");
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      o->eval.data = o->data;
      o->eval.model = o->model;
      o->eval.out = o->out;
      o->eval.detector.weights = o->weights;
      if (!o->against.empty()) {
        if (!o->poses.empty()) throw splatpose::Error("--against and --poses exclude each other");
        if (!pipeline::is_single_object(o->eval.data))
          throw splatpose::Error(o->eval.data.string() + ": --against takes one object, not a folder of objects");
        o->eval.detector.against = o->against;
      }
      if (!o->poses.empty()) {
        if (!pipeline::is_single_object(o->eval.data))
          throw splatpose::Error(o->eval.data.string() + ": --poses takes one object, not a folder of objects");
        o->eval.detector.given_poses = pipeline::load_given_poses(o->poses);
      }
      gpu::Context ctx(global.context_options());
      std::vector<pipeline::EvalSummary> all;
      if (pipeline::is_single_object(o->eval.data))
        all.push_back(pipeline::evaluate_object(ctx, o->eval));
      else
        all = pipeline::evaluate_objects(ctx, o->eval);
      if (o->json_summary) {
        nlohmann::ordered_json j = nlohmann::ordered_json::array();
        for (const auto& s : all)
          j.push_back({{"object", s.object}, {"image_auroc", s.image_auroc}, {"pixel_auroc", s.pixel_auroc},
                       {"aupro", s.aupro}, {"num_images", s.num_images}, {"metrics", fs::absolute(s.metrics_json).string()},
                       {"report", fs::absolute(s.report_html).string()}});
        std::cout << json_text(nlohmann::ordered_json{{"objects", j}}, -1);
        return 0;
      }
      const auto metric = [](double v) { return std::isnan(v) ? std::string("n/a") : std::to_string(v); };
      for (const auto& s : all)
        std::cout << "eval: " << s.object << ": image AUROC " << metric(s.image_auroc) << ", pixel AUROC "
                  << metric(s.pixel_auroc) << ", AUPRO " << metric(s.aupro) << " over " << s.num_images << " images\n  metrics: " << s.metrics_json.string()
                  << "\n  report:  " << s.report_html.string() << "\n";
      return 0;
    };
  });
}

}  // namespace splatpose::cli
