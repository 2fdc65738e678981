// splatpose train: SfM from the known poses, then 3DGS, then the detection threshold
// (pipeline/train_model.hpp). Ctrl-C writes a checkpoint and exits; --resume continues.
#include <spdlog/spdlog.h>

#include <atomic>
#include <csignal>
#include <functional>
#include <iostream>
#include <memory>

#include "cli/verbs.hpp"
#include "cli/pipeline/train_model.hpp"

namespace splatpose::cli {

namespace {
std::atomic<bool> g_stop{false};
extern "C" void on_interrupt(int) { g_stop.store(true); }

// `quick` is a schedule a CPU device finishes in minutes: 3DGS at 200 px (the scorer sees
// 224 px), 5400 iterations, densification every 200 until 3000, SH degree up every 250.
// `reference` is the paper's: 15 000 iterations at the files' size (TrainOptions' defaults).
// Flags given on the command line win over either.
void apply_preset(const std::string& preset, pipeline::TrainModelOptions& o,
                  const std::function<bool(const char*)>& given) {
  if (preset != "quick") return;
  if (!given("--size")) o.max_size = 200;
  if (!given("--iterations")) o.train.iterations = 5400;
  if (!given("--densify-from")) o.train.densify_from = 200;
  if (!given("--densify-interval")) o.train.densify_interval = 200;
  if (!given("--densify-until")) o.train.densify_until = 3000;
  if (!given("--sh-interval")) o.train.sh_interval = 250;
}

std::string duration(double seconds) {
  if (!(seconds >= 0) || seconds > 1e7) return "?";
  const long s = long(seconds + 0.5);
  return s >= 3600 ? fmt::format("{}h{:02}m", s / 3600, s / 60 % 60) : fmt::format("{}m{:02}s", s / 60, s % 60);
}
}  // namespace

void add_train_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  auto o = std::make_shared<pipeline::TrainModelOptions>();
  auto data = std::make_shared<std::string>(), out = std::make_shared<std::string>();
  o->train.checkpoint_every = 1000;  // the library's default is none; a CLI run should survive a crash
  // AbsGS's densification statistic and threshold (the library keeps 3DGS's): it raised the
  // image AUROC on the demo's objects at about the same Gaussian count (engine/train/README.md).
  o->train.absolute_gradient = true;
  o->train.grad_threshold = 4e-4f;
  auto plain_gradient = std::make_shared<bool>(false);
  auto* cmd = app.add_subcommand("train", "SfM from known poses, then 3D Gaussian Splatting (writes MODEL/)");
  cmd->add_option("--data", *data, "MAD-Sim-layout object (transforms.json, train/good)")->required();
  cmd->add_option("--out", *out, "model directory to write")->required();
  auto preset = std::make_shared<std::string>();
  cmd->add_option("--preset", *preset,
                  "schedule: quick (200 px, 5400 iterations; the default on CPU devices) or reference (15000 "
                  "iterations at the files' size; the default on GPUs); flags given override it")
      ->check(CLI::IsMember({"quick", "reference"}));
  cmd->add_option("--iterations", o->train.iterations, "3DGS iterations (quick preset: 5400, reference: 15000)")
      ->default_str("by --preset")->check(CLI::Range(1, 1000000));
  cmd->add_option("--size", o->size, "3DGS training/render size, longer side in px (default: the files', at most 200 with the quick preset; SfM and localisation always use the files' size)")->check(CLI::Range(16, 4096));
  cmd->add_option("--ref-fraction", o->ref_fraction, "train on a seeded random subset of the references")
      ->check(CLI::Range(0.01, 1.0));
  cmd->add_option("--seed", o->train.seed, "seed of the subset, the view order and densification");
  cmd->add_option("--init", o->init, "3DGS initialisation: sfm (points) or random")->check(CLI::IsMember({"sfm", "random"}));
  cmd->add_option("--densify-from", o->train.densify_from, "first densification after this iteration (quick preset: 200, reference: 500)")
      ->default_str("by --preset");
  cmd->add_option("--densify-until", o->train.densify_until, "last densification iteration (quick preset: 3000, reference: 15000)")
      ->default_str("by --preset");
  cmd->add_option("--densify-interval", o->train.densify_interval, "iterations between densifications (quick preset: 200, reference: 1000)")
      ->default_str("by --preset")
      ->check(CLI::PositiveNumber);
  auto* threshold = cmd->add_option("--densify-grad-threshold", o->train.grad_threshold,
                                    "screen-space gradient (NDC) that selects a Gaussian for densification "
                                    "(default 0.0004; 0.0002 with --densify-plain-gradient)")
                        ->check(CLI::PositiveNumber);
  cmd->add_flag("--densify-plain-gradient", *plain_gradient,
                "select by the magnitude of the summed gradient (3DGS) instead of the sum of per-pixel "
                "magnitudes (AbsGS)");
  cmd->add_option("--sh-interval", o->train.sh_interval, "iterations per SH degree step (quick preset: 250, reference: 1000)")
      ->default_str("by --preset")->check(CLI::PositiveNumber);
  cmd->add_option("--checkpoint-every", o->train.checkpoint_every, "iterations between checkpoints (default 1000; 0: only at the end or on Ctrl-C)")
      ->check(CLI::NonNegativeNumber);
  cmd->add_flag("--resume", o->resume, "reuse OUT/sparse and continue from OUT/checkpoint");
  cmd->add_option("--pairs", o->sfm.pairs_per_view, "SfM: matched neighbours per reference (default 15)")->check(CLI::Range(1, 200));
  cmd->add_option("--colmap", o->sfm.colmap, "COLMAP binary (default: colmap on PATH)");
  cmd->add_option("--threshold-margin", o->threshold_margin, "threshold = margin x highest held-out good score")
      ->check(CLI::Range(1.0, 100.0));
  cmd->add_option("--weights", o->weights, "CNN weights file (default: <backbone>.safetensors in $SPLATPOSE_WEIGHTS_DIR, the XDG data folder, share/splatpose, or the source tree; see --version)");
  cmd->add_option("--backbone", o->backbone, "scoring CNN; model.json records it and detect scores with it")
      ->check(CLI::IsMember({"mobilenet_v2", "efficientnet_b4"}));
  cmd->callback([o, data, out, plain_gradient, threshold, preset, cmd, &global, &action] {
    if (*plain_gradient) {
      o->train.absolute_gradient = false;
      if (threshold->count() == 0) o->train.grad_threshold = 2e-4f;
    }
    action = [o, data, out, preset, cmd, &global] {
      o->data = *data;
      o->out = *out;
      o->train.stop = &g_stop;
      o->sfm.stop = &g_stop;  // COLMAP runs in its own process group: Ctrl-C reaches it through this
      o->train.progress_every = 100;
      if (!global.quiet)
        o->train.on_progress = [](const train::Progress& p) {
          spdlog::info("iter {:>6}/{}  loss {:.4f}  PSNR {:5.2f} dB  {:>7} Gaussians  {:5.1f} it/s  ETA {}", p.iteration,
                       p.iterations, p.loss, p.psnr, p.gaussians, p.its_per_s, duration(p.eta_s));
        };
      std::signal(SIGINT, on_interrupt);
      std::signal(SIGTERM, on_interrupt);
      gpu::Context ctx(global.context_options());
      const bool cpu = ctx.info().type == gpu::DeviceType::cpu;
      const std::string schedule = !preset->empty() ? *preset : (cpu ? "quick" : "reference");
      apply_preset(schedule, *o, [cmd](const char* flag) { return cmd->count(flag) > 0; });
      spdlog::info("schedule: {}{}", schedule,
                   preset->empty() ? (cpu ? " (the default on a CPU device)" : " (the default on a GPU)") : "");
      const pipeline::TrainModelResult r = pipeline::train_model(ctx, *o);
      std::signal(SIGINT, SIG_DFL);
      std::signal(SIGTERM, SIG_DFL);
      if (r.interrupted) {
        std::cerr << "splatpose: interrupted at iteration " << r.train.iterations_done << "; checkpoint written, continue with"
                  << " --resume\n";
        return 1;
      }
      std::cout << "train: " << r.info.object << ": SfM " << r.sfm.points << " points in " << r.sfm.total_ms / 1000
                << " s; 3DGS " << r.train.iterations_done << " iterations in " << r.train.seconds << " s, "
                << r.train.model.size() << " Gaussians, final PSNR " << r.train.final_psnr << " dB\n";
      if (r.info.threshold)
        std::cout << "  threshold " << *r.info.threshold << " (" << r.info.threshold_rule << ")\n";
      std::cout << "  model: " << o->out.string() << "\n";
      return 0;
    };
  });
}

}  // namespace splatpose::cli
