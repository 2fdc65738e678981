// splatpose: one binary, one verb per stage (see README and cli.md).
// Exit codes: 0 success, 1 runtime failure (one line on stderr), 2 usage error, 3 an
// anomaly found by detect --fail-on-anomaly.
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <malloc.h>

#include <csignal>
#include <filesystem>
#include <iostream>

#include "cli/verbs.hpp"
#include "engine/core/error.hpp"
#include "engine/core/sha256.hpp"
#include "scoring/scorer.hpp"

int main(int argc, char** argv) {
  // glibc: keep freed memory in the heap rather than returning it to the kernel. The
  // per-query buffers (SIFT pyramids, images) otherwise come back as fresh pages that
  // fault in on every query; `bench` measured localisation features at 67-89 ms instead
  // of 39-43 ms with these settings (same binary, same model).
  mallopt(M_MMAP_THRESHOLD, 256 << 20);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  mallopt(M_TOP_PAD, 64 << 20);
  // Past a file-size limit (ulimit -f) a write fails with EFBIG, reported per file like a
  // full disk, instead of the default SIGXFSZ killing the run mid-batch.
  std::signal(SIGXFSZ, SIG_IGN);
  using namespace splatpose::cli;
  CLI::App app{"splatpose: pose-agnostic 3D anomaly detection with Gaussian splatting on Vulkan"};
  app.require_subcommand(1);
  app.set_version_flag("--version", [] {
    const std::filesystem::path weights = splatpose::scoring::default_weights_path();
    std::error_code ec;
    std::string found = "not found (ci/fetch-weights.sh)";
    if (std::filesystem::is_regular_file(weights, ec)) {
      const std::string sha = splatpose::sha256_file_hex(weights);
      found = weights.string() + "\n  sha256 " + sha +
              (sha == splatpose::scoring::pinned_weights_sha256("mobilenet_v2") ? " (the pinned conversion)"
                                                                                 : " (NOT the pinned conversion)");
    }
    return std::string("splatpose " SPLATPOSE_VERSION "\nCNN weights: ") + found;
  });
  // Global options are accepted after the verb too (`splatpose detect ... --quiet`).
  app.fallthrough();
  // --help shows each option's default from its variable (verbs inherit this).
  app.option_defaults()->always_capture_default();
  GlobalOptions global;
  app.add_option("--device", global.device, "Vulkan device: index or name substring (default: discrete > integrated > CPU)");
  app.add_option("--log-level", global.log_level, "trace, debug, info, warn, error, off")
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "off"}));
  app.add_flag("--quiet", global.quiet, "only errors");
  app.add_flag("--core-features", global.core_features,
               "use no optional Vulkan feature (subgroup operations, float atomics, 64-bit integers): every "
               "kernel takes its fallback, as on a minimal device; to rule out a driver's optional path");

  Action action;
  add_verbs(app, global, action);

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
  // Logs go to stderr: stdout carries results (--json summaries, devices --json).
  spdlog::set_default_logger(spdlog::stderr_color_mt("splatpose"));
  spdlog::set_level(global.quiet ? spdlog::level::err : spdlog::level::from_str(global.log_level));
  spdlog::set_pattern("%^[%l]%$ %v");
  try {
    return action ? action() : 2;
  } catch (const splatpose::Error& e) {
    std::cerr << "splatpose: error: " << e.what() << "\n";
    return 1;
  } catch (const std::bad_alloc&) {
    std::cerr << "splatpose: error: out of host memory\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "splatpose: error: " << e.what() << "\n";
    return 1;
  }
}
