// The verbs of the command line, in the order of the CLI contract (and of `--help`).
#include "cli/verbs.hpp"

#include "cli/pipeline/pose_refinement.hpp"

namespace splatpose::cli {

void add_verbs(CLI::App& app, const GlobalOptions& global, Action& action) {
  for (AddVerb* add : {add_devices_verb, add_synth_verb, add_train_verb, add_render_verb, add_localize_verb,
                        add_detect_verb, add_eval_verb, add_features_verb, add_bench_verb, add_serve_verb,
                        add_inspect_verb})
    add(app, global, action);
}

CLI::Option* add_refine_option(CLI::App* cmd, pipeline::RefineMode& mode) {
  return cmd
      ->add_option_function<std::string>(
          "--refine", [&mode](const std::string& name) { mode = *pipeline::parse_refine_mode(name); },
          "photometric pose refinement through the renderer: auto (where PnP fails or keeps fewer than " +
              std::to_string(pipeline::kFewInliers) + " inliers), always or never")
      ->check(CLI::IsMember({"auto", "always", "never"}))
      ->type_name("MODE")
      ->default_str("auto");
}

}  // namespace splatpose::cli
