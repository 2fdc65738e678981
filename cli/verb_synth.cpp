// splatpose synth: one synthetic MAD-Sim-style object (see synth/synth.hpp).
#include <spdlog/spdlog.h>

#include <algorithm>
#include <iostream>
#include <memory>

#include "cli/verbs.hpp"
#include "assets/synth/synth.hpp"

namespace splatpose::cli {

void add_synth_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  auto o = std::make_shared<synth::SynthOptions>();
  auto* cmd = app.add_subcommand("synth", "Generate a synthetic MAD-Sim-style object with ground truth");
  cmd->add_option("--out", o->out, "output object directory")->required();
  cmd->add_option("--seed", o->seed, "object seed (same seed, same bytes)");
  cmd->add_option("--preset", o->preset, "tiny (96 px, 40 views, 8 queries/type) or madsim (800 px, 210 views, 75/type)")
      ->check(CLI::IsMember(synth::synth_presets()));
  cmd->add_option("--size", o->size, "image side in px, overrides the preset")->check(CLI::Range(16, 4096));
  cmd->add_option("--views", o->views, "reference views, evenly spread over the 210-view rig")->check(CLI::Range(1, 210));
  cmd->add_option("--rig", o->rig, "reference cameras: sphere (all around, as MAD-Sim) or hemisphere (upper half)")
      ->check(CLI::IsMember(synth::synth_rigs()));
  cmd->add_option("--queries", o->queries, "queries per type")->check(CLI::NonNegativeNumber);
  cmd->add_option("--shape", o->shape, "named shape; default: chosen by the seed")
      ->check(CLI::IsMember(synth::synth_shapes()));
  cmd->add_flag("--clean-twins", o->clean_twins,
                "also write ground_truth/clean/<type>/<n>.png: each query without its defect (for eval --against)");
  cmd->add_option("--specular", o->specular, "scale of every highlight (default 1; 0 = matte), for studies")
      ->check(CLI::Range(0.0, 4.0));
  cmd->add_option("--threads", o->threads, "worker threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      if (!global.quiet) {
        o->progress = [last = -1](int done, int total) mutable {
          int pct = total > 0 ? 100 * done / total : 100;
          if (pct / 10 != last / 10 || done == total) spdlog::info("synth: {}/{} images", done, total);
          last = pct;
        };
      }
      synth::SynthSummary s = synth::generate_object(*o);
      double median = 0;
      if (!s.defects.empty()) {
        std::vector<double> f;
        for (const auto& d : s.defects) f.push_back(d.fraction);
        std::nth_element(f.begin(), f.begin() + f.size() / 2, f.end());
        median = f[f.size() / 2];
      }
      std::cout << "synth: " << s.shape << " with " << s.parts << " parts in " << s.colours << " colours, "
                << s.references << " references and " << s.queries << " queries at " << s.size << " px in "
                << s.seconds << " s (median defect " << 100 * median << " % of the image)\n"
                << "  object: " << s.out.string() << "\n  contact sheet: " << s.contact_sheet.string() << "\n";
      return 0;
    };
  });
}

}  // namespace splatpose::cli
