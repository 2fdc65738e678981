// The verb registry: each cli/verb_<name>.cpp registers itself; main() adds them in the
// order of cli.md (then any others by name), and the contract's verbs that no file
// provides as "not implemented yet".
#include <algorithm>
#include <iostream>
#include <map>
#include <string>

#include "cli/verbs.hpp"

namespace splatpose::cli {

namespace {
// Function-local so registration order across translation units does not matter.
std::map<std::string, VerbAdder>& registry() {
  static std::map<std::string, VerbAdder> verbs;
  return verbs;
}
const char* const kContractOrder[] = {"devices", "synth", "train", "render", "localize", "detect",
                                      "eval",    "features", "bench", "serve",  "inspect"};
}  // namespace

VerbRegistration::VerbRegistration(const char* name, VerbAdder adder) { registry()[name] = adder; }

void add_registered_verbs(CLI::App& app, const GlobalOptions& global, Action& action) {
  std::map<std::string, VerbAdder> rest = registry();
  for (const char* name : kContractOrder) {
    auto it = rest.find(name);
    if (it == rest.end()) continue;
    it->second(app, global, action);
    rest.erase(it);
  }
  for (const auto& [name, adder] : rest) adder(app, global, action);
}

// Verbs of the CLI contract whose stages are not built yet: they say so and fail, rather
// than pretend. Each is replaced by its real implementation once that is built.
void add_pending_verbs(CLI::App& app, Action& action) {
  struct Pending {
    const char* name;
    const char* what;
  };
  static const Pending pending[] = {
      {"synth", "generate a synthetic MAD-Sim-style object"},
      {"train", "SfM from known poses, then 3D Gaussian Splatting"},
      {"render", "render a Gaussian-splatting model at the cameras of a transforms.json"},
      {"localize", "estimate the pose of query images"},
      {"detect", "localise, render and score query images"},
      {"eval", "detect over OBJ/test and compute image/pixel AUROC and AUPRO"},
      {"features", "write the CNN scorer's input and taps for one image"},
      {"bench", "per-stage timings"},
  };
  for (const Pending& p : pending) {
    if (!app.get_subcommands([&](CLI::App* s) { return s->get_name() == p.name; }).empty()) continue;  // already provided by a real verb
    auto* cmd = app.add_subcommand(p.name, std::string(p.what) + " (not implemented yet)");
    cmd->allow_extras();
    std::string name = p.name;
    cmd->callback([&action, name] {
      action = [name] {
        std::cerr << "splatpose: error: '" << name << "' is not implemented yet in this build (see README, Status)\n";
        return 1;
      };
    });
  }
}

}  // namespace splatpose::cli
