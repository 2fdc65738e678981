// splatpose bench: per-stage timings of detect on an object's queries (mean and p95 per
// query), with the training stages recorded in model.json, as JSON.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>

#include "cli/verbs.hpp"
#include "engine/core/atomic_file.hpp"
#include "engine/core/json_text.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/madsim.hpp"
#include "engine/vk/device_info.hpp"
#include "cli/pipeline/detector.hpp"
#include "engine/core/percentile.hpp"
#include "engine/core/stopwatch.hpp"
#include "splatpose/inspector.hpp"

namespace splatpose::cli {

namespace fs = std::filesystem;
using json = nlohmann::ordered_json;

static json summary(std::vector<double> v) {
  if (v.empty()) return nullptr;
  std::sort(v.begin(), v.end());
  double sum = 0;
  for (double x : v) sum += x;
  return {{"mean", sum / v.size()}, {"p95", nearest_rank(v, 0.95)}, {"median", v[v.size() / 2]}, {"n", v.size()}};
}

// One value per query and pass name (a pass recorded several times in one call is summed).
static void add_gpu_passes(std::map<std::string, std::vector<double>>& t, const std::string& prefix,
                           const std::vector<gpu::StageTime>& stages) {
  std::map<std::string, double> per_pass;
  for (const gpu::StageTime& s : stages) per_pass[s.name] += s.ms;
  for (const auto& [name, ms] : per_pass) t[prefix + name].push_back(ms);
}

// The queries bench times: evenly spread over the (type-ordered) queries, so every type is
// represented.
static void pick_queries(const MadSimObject& object, int n, std::vector<fs::path>& paths, std::vector<std::string>& names) {
  n = std::min<int>(n, int(object.queries.size()));
  for (int k = 0; k < n; ++k) {
    const QueryImage& q = object.queries[std::size_t(k) * object.queries.size() / n];
    paths.push_back(q.image_path);
    names.push_back(q.name);
  }
}

// --warm: what a line-side program sees through splatpose::Inspector: the cold start (open
// the model: device, pipelines, index, CNN; then the first image) beside the warm
// per-query stages after the warm-up.
static json warm_bench(const std::string& model, const std::string& data, const InspectorOptions& io, int queries,
                       int warmup) {
  const pipeline::ModelInfo info = pipeline::read_model_info(model);
  LoadOptions load;
  load.size = std::max(info.camera.width, info.camera.height);
  const MadSimObject object = open_madsim(data, load);
  if (object.queries.empty()) fail_file(fs::path(data) / "test", "has no query images");
  std::vector<fs::path> paths;
  std::vector<std::string> names;
  pick_queries(object, 1 + warmup + queries, paths, names);
  auto t0 = Clock::now();
  Inspector inspector(model, io);
  const double open_ms = ms_since(t0);
  t0 = Clock::now();
  inspector.detect(paths[0], names[0]);
  const double first_ms = ms_since(t0);
  std::map<std::string, std::vector<double>> t;
  for (std::size_t k = 1; k < paths.size(); ++k) {
    t0 = Clock::now();
    const Inspection r = inspector.detect(paths[k], names[k]);
    const double wall = ms_since(t0);
    if (k <= std::size_t(warmup)) continue;
    t["localize"].push_back(r.localize_ms);
    if (r.scored) t["render"].push_back(r.render_ms), t["score"].push_back(r.score_ms);
    t["total"].push_back(r.total_ms);
    t["call"].push_back(wall);  // detect() as the caller sees it, decoding included
  }
  json per_query = json::object();
  for (const char* key : {"localize", "render", "score", "total", "call"}) {
    std::vector<double> v = t[key];
    json sj = summary(v);
    if (!v.empty()) {
      std::sort(v.begin(), v.end());
      sj["p50"] = nearest_rank(v, 0.5);
      sj["p99"] = nearest_rank(v, 0.99);
    }
    per_query[key] = sj;
  }
  return {{"mode", "warm: splatpose::Inspector"},
          {"object", info.object},
          {"image_size", {info.camera.width, info.camera.height}},
          {"cold_ms", {{"open_model", open_ms}, {"first_query", first_ms}, {"total", open_ms + first_ms}}},
          {"per_query_ms", per_query}};
}

void add_bench_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  struct Opts {
    std::string data, model, out, weights;
    int queries = 20;
    int warmup = 2;
    pipeline::DetectorOptions detector;
    bool warm = false;
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand("bench", "Per-stage timings of detect (mean, p95) and of training, as JSON");
  cmd->add_option("--data", o->data, "object whose test queries are timed")->required();
  cmd->add_option("--model", o->model, "model directory written by train")->required();
  cmd->add_option("--out", o->out, "JSON file (default: stdout)");
  cmd->add_option("--queries", o->queries, "queries timed, spread over the types (default 20)")->check(CLI::PositiveNumber);
  cmd->add_option("--warmup", o->warmup, "untimed queries first (default 2)")->check(CLI::NonNegativeNumber);
  cmd->add_option("--localizer", o->detector.localizer.method, "inprocess (default) or colmap")
      ->check(CLI::IsMember({"inprocess", "colmap"}));
  add_refine_option(cmd, o->detector.refine);
  cmd->add_option("--weights", o->weights, "CNN weights");
  cmd->add_flag("--warm", o->warm,
                "time through splatpose::Inspector: the cold start (open the model, first query) beside warm "
                "per-query stages (p50, p95, p99)");
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      if (o->warm) {
        if (o->detector.localizer.method != "inprocess")
          throw Error("bench --warm times splatpose::Inspector, which localises in process: drop --localizer colmap");
        const json j = warm_bench(o->model, o->data, InspectorOptions{global.device, o->weights, {}, {}}, o->queries,
                                  o->warmup);
        if (o->out.empty()) std::cout << json_text(j);
        else write_text_atomically(o->out, json_text(j));
        return 0;
      }
      o->detector.weights = o->weights;
      gpu::Context ctx(global.context_options());
      pipeline::Detector detector(ctx, o->model, o->detector);
      LoadOptions load;
      load.size = std::max(detector.model().camera.width, detector.model().camera.height);
      const MadSimObject object = open_madsim(o->data, load);
      if (object.queries.empty()) fail_file(fs::path(o->data) / "test", "has no query images");
      std::vector<fs::path> paths;
      std::vector<std::string> names;
      pick_queries(object, o->queries + o->warmup, paths, names);
      const int n = int(paths.size());
      std::map<std::string, std::vector<double>> t;
      std::map<std::string, int> status;
      for (int k = 0; k < n; ++k) {
        const pipeline::Detection d = detector.detect_one(paths[k], names[k]);
        if (k < o->warmup) continue;
        status[d.pose.status]++;
        t["localize"].push_back(d.localize_ms);
        if (d.scored) {  // a query that failed to localise was neither rendered nor scored
          t["render"].push_back(d.render_ms);
          t["score"].push_back(d.score_ms);
        }
        t["total"].push_back(d.total_ms);
        t["localize.features"].push_back(d.pose.features_ms);
        t["localize.retrieval"].push_back(d.pose.retrieval_ms);
        t["localize.matching"].push_back(d.pose.matching_ms);
        t["localize.pnp"].push_back(d.pose.pnp_ms);
        t["localize.refine"].push_back(d.pose.refine_ms);
        t["localize.photometric"].push_back(d.pose.photometric_ms);
        add_gpu_passes(t, "render.gpu.", d.render_gpu);
        add_gpu_passes(t, "score.gpu.", d.score_gpu);
      }
      json per_query = json::object();
      for (const char* key : {"localize", "render", "score", "total", "localize.features", "localize.retrieval",
                              "localize.matching", "localize.pnp", "localize.refine", "localize.photometric"})
        per_query[key] = summary(t[key]);
      for (const auto& [key, values] : t)
        if (key.find(".gpu.") != std::string::npos) per_query[key] = summary(values);
      json j;
      j["device"] = ctx.info().name;
      j["object"] = detector.model().object;
      j["image_size"] = {detector.model().camera.width, detector.model().camera.height};
      j["localizer"] = o->detector.localizer.method;
      j["per_query_ms"] = per_query;
      j["localization"] = status;
      if (!detector.model().json_extra.empty()) j["training"] = json::parse(detector.model().json_extra);
      const std::string text = json_text(j);
      if (o->out.empty())
        std::cout << text;
      else
        write_text_atomically(o->out, text);
      return 0;
    };
  });
}

}  // namespace splatpose::cli
