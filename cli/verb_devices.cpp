#include <iostream>
#include <nlohmann/json.hpp>

#include "cli/verbs.hpp"
#include "engine/vk/device_info.hpp"

namespace splatpose::cli {

void add_devices_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  auto* cmd = app.add_subcommand("devices", "List Vulkan devices and the capabilities the engine uses");
  auto json = std::make_shared<bool>(false);
  cmd->add_flag("--json", *json, "machine-readable output");
  cmd->callback([&global, &action, json] {
    action = [&global, json] {
      auto devices = gpu::enumerate_devices();
      if (global.core_features)
        for (gpu::DeviceInfo& d : devices) d = gpu::without_optional_features(d);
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

}  // namespace splatpose::cli
