#include <iostream>
#include <nlohmann/json.hpp>

#include "cli/verbs.hpp"
#include "engine/device_info.hpp"

namespace splatpose::cli {

void add_devices_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  auto* cmd = app.add_subcommand("devices", "List Vulkan devices and the capabilities the engine uses");
  auto json = std::make_shared<bool>(false);
  cmd->add_flag("--json", *json, "machine-readable output");
  cmd->callback([&global, &action, json] {
    action = [&global, json] {
      auto devices = gpu::enumerate_devices();
      const gpu::DeviceInfo& chosen = gpu::select_device(devices, global.device);
      if (*json) {
        nlohmann::json out = {{"selected", chosen.index}, {"devices", nlohmann::json::array()}};
        for (const auto& d : devices) out["devices"].push_back(gpu::to_json(d));
        std::cout << out.dump(2) << "\n";
      } else {
        for (const auto& d : devices)
          std::cout << gpu::describe(d) << (d.index == chosen.index ? "    (selected)\n" : "");
      }
      return 0;
    };
  });
}

// Verbs of the CLI contract whose stages are not built yet: they say so and fail, rather
// than pretend. Each is replaced by its real implementation as its issue lands.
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
