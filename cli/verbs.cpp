// The verbs of the command line, in the order of the CLI contract (and of `--help`).
#include "cli/verbs.hpp"

namespace splatpose::cli {

void add_verbs(CLI::App& app, const GlobalOptions& global, Action& action) {
  for (AddVerb* add : {add_devices_verb, add_synth_verb, add_train_verb, add_render_verb, add_localize_verb,
                        add_detect_verb, add_eval_verb, add_features_verb, add_bench_verb, add_serve_verb,
                        add_inspect_verb})
    add(app, global, action);
}

}  // namespace splatpose::cli
