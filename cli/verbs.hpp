#pragma once
// Each verb registers its sub-command and returns the action to run once parsing is done.
#include <CLI/CLI.hpp>
#include <functional>
#include <string>

namespace splatpose::cli {

struct GlobalOptions {
  std::string device;  // --device N|NAME
  std::string log_level = "info";
  bool quiet = false;
};

using Action = std::function<int()>;  // exit code

void add_devices_verb(CLI::App& app, const GlobalOptions& global, Action& action);
void add_inspect_verb(CLI::App& app, Action& action);
void add_synth_verb(CLI::App& app, const GlobalOptions& global, Action& action);
void add_render_verb(CLI::App& app, const GlobalOptions& global, Action& action);
void add_pending_verbs(CLI::App& app, Action& action);

}  // namespace splatpose::cli
