#pragma once
// Each verb registers its sub-command and returns the action to run once parsing is done.
#include <CLI/CLI.hpp>
#include <functional>
#include <string>

#include "engine/vk/context.hpp"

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

// A verb is one file cli/verb_<name>.cpp that registers itself at static-init time:
//   static const VerbRegistration reg{"name", add_name_verb};
// main() adds the registered verbs in the order of cli.md, so adding a verb touches
// nothing but its own file.
using VerbAdder = void (*)(CLI::App& app, const GlobalOptions& global, Action& action);
struct VerbRegistration {
  VerbRegistration(const char* name, VerbAdder adder);
};
void add_registered_verbs(CLI::App& app, const GlobalOptions& global, Action& action);

// Verbs of the contract that no file registered: they say they are not built and fail.
void add_pending_verbs(CLI::App& app, Action& action);

}  // namespace splatpose::cli
