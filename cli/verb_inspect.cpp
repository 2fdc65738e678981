// splatpose inspect: checks a MAD-Sim-layout object (every file present, readable and of
// one size) and prints what it holds. The first problem is one line naming the file.
#include <iostream>
#include <map>
#include <memory>

#include "cli/verbs.hpp"
#include "engine/dataset/madsim.hpp"

namespace splatpose::cli {

void add_inspect_verb(CLI::App& app, const GlobalOptions&, Action& action) {
  struct Opts {
    std::string data;
    std::optional<int> size;
    bool decode = true;
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("inspect", "Check a MAD-Sim-layout object and summarise it");
  cmd->add_option("--data", o->data, "object directory")->required();
  cmd->add_option("--size", o->size, "load size (longer side, px)")->check(CLI::PositiveNumber);
  cmd->add_flag("!--no-decode", o->decode, "check headers only, do not decode pixels");
  cmd->callback([o, &action] {
    action = [o] {
      LoadOptions load;
      load.size = o->size;
      MadSimObject obj = open_madsim(o->data, load);
      if (o->decode) {
        for (const ReferenceView& v : obj.references) load_rgb(obj, v.image_path);
        for (const QueryImage& q : obj.queries) {
          load_rgb(obj, q.image_path);
          load_mask(obj, q);
        }
      }
      std::map<std::string, int> per_type;
      for (const QueryImage& q : obj.queries) ++per_type[q.type];
      std::cout << obj.object_name << ": " << obj.references.size() << " reference views, " << obj.queries.size()
                << " queries";
      for (const auto& [type, n] : per_type) std::cout << (type == per_type.begin()->first ? " (" : ", ") << type << " " << n;
      std::cout << (per_type.empty() ? "" : ")") << "\n"
                << "  images " << obj.file_width << "x" << obj.file_height << " on disk, loaded at "
                << obj.intrinsics.width << "x" << obj.intrinsics.height << ", fx " << obj.intrinsics.fx << " fy "
                << obj.intrinsics.fy << " cx " << obj.intrinsics.cx << " cy " << obj.intrinsics.cy << "\n";
      return 0;
    };
  });
}

}  // namespace splatpose::cli
