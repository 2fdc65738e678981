#pragma once
// The verbs: each adds its sub-command and sets the action to run once parsing is done.
#include <CLI/CLI.hpp>
#include <functional>
#include <string>

#include "engine/vk/context.hpp"

namespace splatpose::pipeline {
enum class RefineMode;  // cli/pipeline/pose_refinement.hpp
}

namespace splatpose::cli {

struct GlobalOptions {
  std::string device;  // --device N|NAME
  std::string log_level = "info";
  bool quiet = false;
  bool core_features = false;  // --core-features

  gpu::ContextOptions context_options() const {
    gpu::ContextOptions o;
    o.device = device;
    o.core_features_only = core_features;
    return o;
  }
};

using Action = std::function<int()>;  // exit code

// A verb's adder: adds its sub-command to `app` and, when that is parsed, sets `action`.
using AddVerb = void(CLI::App& app, const GlobalOptions& global, Action& action);
// One per verb, each defined in its own file, cli/verb_<name>.cpp.
AddVerb add_devices_verb, add_synth_verb, add_train_verb, add_render_verb, add_localize_verb, add_detect_verb,
    add_eval_verb, add_features_verb, add_bench_verb, add_serve_verb, add_inspect_verb;

// --refine auto|always|never, shared by the verbs that localise.
CLI::Option* add_refine_option(CLI::App* cmd, pipeline::RefineMode& mode);

// All of them, in the order of the CLI contract (cli/verbs.cpp).
void add_verbs(CLI::App& app, const GlobalOptions& global, Action& action);

}  // namespace splatpose::cli
