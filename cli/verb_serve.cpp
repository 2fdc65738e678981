// splatpose serve: one model kept warm (device, pipelines, matcher index, model), answering
// requests as JSON lines on stdin/stdout through splatpose::Inspector.
#include <spdlog/spdlog.h>

#include <csignal>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>
#include <splatpose/inspector.hpp>

#include "cli/verbs.hpp"
#include "engine/core/error.hpp"
#include "engine/core/json_text.hpp"

namespace splatpose::cli {

namespace {

using json = nlohmann::ordered_json;

volatile std::sig_atomic_t g_stop = 0;
void on_stop(int) { g_stop = 1; }

// SIGTERM and SIGINT end the service after the request in progress; without SA_RESTART a
// read waiting for the next request returns at once.
void install_stop_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_stop;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = 0;
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
}

// One request line -> one response line; never throws for a bad request.
json answer(Inspector& inspector, const std::string& line, long number) {
  json request;
  try {
    request = json::parse(line);
  } catch (const json::exception& e) {
    return {{"id", nullptr}, {"error", "request " + std::to_string(number) + ": not JSON (" + e.what() + ")"}};
  }
  const json id = request.is_object() && request.contains("id") ? request["id"] : json(nullptr);
  if (!request.is_object() || !request.contains("image") || !request["image"].is_string())
    return {{"id", id}, {"error", "request " + std::to_string(number) + ": needs \"image\": \"PATH\""}};
  const std::string image = request["image"].get<std::string>();
  const std::string name = request.contains("name") && request["name"].is_string() ? request["name"].get<std::string>() : "";
  json response = {{"id", id}};
  try {
    const Inspection r = inspector.detect(image, name);
    const json result = json::parse(r.json);
    for (const auto& [key, value] : result.items()) response[key] = value;
  } catch (const Error& e) {  // e.g. an output file that cannot be written
    response["error"] = e.what();
  }
  return response;
}

}  // namespace

static void add_serve_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  struct Opts {
    std::string model, listen;
    InspectorOptions inspector;
    std::string out, weights;
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand(
      "serve", "Keep a model warm and answer requests: one JSON line per request on stdin, one result line on stdout");
  cmd->add_option("--model", o->model, "model directory written by train")->required();
  cmd->add_option("--out", o->out, "where per-image files go (maps/, masks/, heatmaps/, overlays/, panels/, renders/); "
                                   "default: none");
  cmd->add_option("--threshold", o->inspector.threshold, "raw anomaly-map threshold (default: the model's)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--weights", o->weights, "CNN weights file (default: see --version)");
  cmd->add_option("--listen", o->listen, "HOST:PORT for HTTP (not built yet: JSON lines on stdin/stdout only)");
  cmd->footer(
      "Request:  {\"image\": \"PATH\", \"id\": ANY, \"name\": \"NAME\"}   (id and name optional)\n"
      "Response: {\"id\": ANY, ...one results.json entry of detect...} or {\"id\": ANY, \"error\": \"...\"}\n"
      "A bad request gets an error line and the service goes on; end of input, SIGTERM or SIGINT end it\n"
      "after the request in progress (exit 0).");
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      if (!o->listen.empty())
        throw Error("serve --listen: HTTP is not built yet; send JSON lines on stdin instead");
      o->inspector.device = global.device;
      o->inspector.weights = o->weights;
      o->inspector.out_dir = o->out;
      Inspector inspector(o->model, o->inspector);
      install_stop_handlers();
      spdlog::info("serve: {} ready, one JSON request per line on stdin", o->model);
      std::string line;
      long number = 0, answered = 0;
      while (!g_stop && std::getline(std::cin, line)) {
        ++number;
        if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
        std::cout << json_text(answer(inspector, line, number), -1) << std::flush;
        ++answered;
      }
      spdlog::info("serve: {} after {} requests", g_stop ? "stopped" : "end of input", answered);
      return 0;
    };
  });
}

static const VerbRegistration registration{"serve", add_serve_verb};

}  // namespace splatpose::cli
