// splatpose serve: one model kept warm (device, pipelines, matcher index, model), answering
// requests through splatpose::Inspector: JSON lines on stdin/stdout, or HTTP (--listen).
#include <spdlog/spdlog.h>
#include <poll.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <string_view>
#include <utility>
#include <condition_variable>
#include <deque>
#include <csignal>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <splatpose/inspector.hpp>
#include <thread>

#include "cli/verbs.hpp"
#include "engine/core/error.hpp"
#include "engine/core/json_text.hpp"
#include "engine/core/percentile.hpp"
// Last: <resolv.h>, which it includes, defines a macro `_res` that Eigen's headers use as a name.
#include <httplib.h>

namespace splatpose::cli {

namespace {

using json = nlohmann::ordered_json;
namespace fs = std::filesystem;

std::atomic<bool> g_stop{false};  // lock-free: set from the signal handler
void on_stop(int) { g_stop = true; }

// SIGTERM and SIGINT end the service after the request in progress (the loops below look at
// g_stop between requests and at least every 200 ms while waiting).
void install_stop_handlers() {
  struct sigaction sa {};
  sa.sa_handler = on_stop;
  sigemptyset(&sa.sa_mask);
  sa.sa_flags = 0;
  sigaction(SIGTERM, &sa, nullptr);
  sigaction(SIGINT, &sa, nullptr);
}

// A request's name labels its output files under --out: a relative path that stays there.
bool safe_name(const std::string& name) {
  const fs::path p(name);
  if (name.empty() || p.is_absolute()) return false;
  for (const fs::path& part : p)
    if (part == ".." || part == "." || part.empty()) return false;
  return true;
}

// Posted and base64 images pass through a private folder (mode 0700) that goes when the
// service does.
class ScratchFolder {
 public:
  ScratchFolder() {
    std::string name = (fs::temp_directory_path() / "splatpose-serve-XXXXXX").string();
    if (!::mkdtemp(name.data())) throw Error(name + ": cannot create a scratch folder");
    dir_ = name;
  }
  ~ScratchFolder() {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  ScratchFolder(const ScratchFolder&) = delete;
  ScratchFolder& operator=(const ScratchFolder&) = delete;
  const fs::path& dir() const { return dir_; }

 private:
  fs::path dir_;
};

// A file written for one request and removed when it is answered, whatever happens.
struct RequestFile {
  fs::path path;
  RequestFile(fs::path p, const std::string& bytes) : path(std::move(p)) {
    std::ofstream f(path, std::ios::binary);
    f.write(bytes.data(), std::streamsize(bytes.size()));
    if (!f.flush()) throw Error(path.string() + ": cannot write the request's image");
  }
  ~RequestFile() {
    std::error_code ec;
    fs::remove(path, ec);
  }
};

// RFC 4648 base64 (padding optional, whitespace ignored); nullopt on any other character.
std::optional<std::string> decode_base64(const std::string& text) {
  std::string out;
  std::uint32_t bits = 0;
  int count = 0;
  for (const char c : text) {
    int v;
    if (c >= 'A' && c <= 'Z') v = c - 'A';
    else if (c >= 'a' && c <= 'z') v = c - 'a' + 26;
    else if (c >= '0' && c <= '9') v = c - '0' + 52;
    else if (c == '+') v = 62;
    else if (c == '/') v = 63;
    else if (c == '=' || c == '\n' || c == '\r' || c == ' ') continue;
    else return std::nullopt;
    bits = (bits << 6) | std::uint32_t(v);
    if ((count += 6) >= 8) {
      count -= 8;
      out.push_back(char((bits >> count) & 0xff));
    }
  }
  return out;
}

std::string extension_of(const std::string& bytes);

// HTTP requests reach the one Inspector in arrival order (tickets); at most `capacity` wait
// behind the one in progress, the rest are turned away (503) so a burst cannot pile up.
class TicketQueue;
class Metrics;

// One model the service holds, by the name of its folder.
struct Served;
Served* pick(const std::vector<std::unique_ptr<Served>>& models, const std::string& wanted, std::string& error);
Inspector& inspector_of(Served& m);

// One request line -> one response line; never throws for a bad request.
json answer(const std::vector<std::unique_ptr<Served>>& models, const ScratchFolder& scratch, const std::string& line,
            long number) {
  json request;
  try {
    request = json::parse(line);
  } catch (const json::exception& e) {
    return {{"id", nullptr}, {"error", "request " + std::to_string(number) + ": not JSON (" + e.what() + ")"}};
  }
  const json id = request.is_object() && request.contains("id") ? request["id"] : json(nullptr);
  const bool path = request.is_object() && request.contains("image") && request["image"].is_string();
  const bool inline_image = request.is_object() && request.contains("image_base64") && request["image_base64"].is_string();
  if (path == inline_image)
    return {{"id", id},
            {"error", "request " + std::to_string(number) + ": needs \"image\": \"PATH\" or \"image_base64\": \"...\""}};
  std::optional<RequestFile> file;
  if (inline_image) {
    const std::optional<std::string> bytes = decode_base64(request["image_base64"].get<std::string>());
    if (!bytes || bytes->empty())
      return {{"id", id}, {"error", "request " + std::to_string(number) + ": \"image_base64\" is not base64"}};
    try {
      file.emplace(scratch.dir() / ("line-" + std::to_string(number) + extension_of(*bytes)), *bytes);
    } catch (const Error& e) {
      return {{"id", id}, {"error", e.what()}};
    }
  }
  const std::string image = file ? file->path.string() : request["image"].get<std::string>();
  const std::string name = request.contains("name") && request["name"].is_string() ? request["name"].get<std::string>()
                           : file ? "request-" + std::to_string(number)
                                  : "";
  if (!name.empty() && !safe_name(name))
    return {{"id", id}, {"error", "request " + std::to_string(number) + ": \"name\" must be a relative path without . or .."}};
  std::string error;
  Served* model = pick(models, request.contains("model") && request["model"].is_string()
                                   ? request["model"].get<std::string>() : "", error);
  if (!model) return {{"id", id}, {"error", "request " + std::to_string(number) + ": " + error}};
  json response = {{"id", id}};
  try {
    const Inspection r = inspector_of(*model).detect(image, name);
    const json result = json::parse(r.json);
    for (const auto& [key, value] : result.items()) response[key] = value;
  } catch (const Error& e) {  // e.g. an output file that cannot be written
    response["error"] = e.what();
  }
  return response;
}

class TicketQueue {
 public:
  explicit TicketQueue(int capacity) : capacity_(std::uint64_t(capacity)) {}
  std::optional<std::uint64_t> enter() {
    std::lock_guard lock(mutex_);
    if (next_ - serving_ > capacity_) return std::nullopt;
    return next_++;
  }
  void wait_turn(std::uint64_t ticket) {
    std::unique_lock lock(mutex_);
    turn_.wait(lock, [&] { return serving_ == ticket; });
  }
  void leave() {
    std::lock_guard lock(mutex_);
    ++serving_;
    turn_.notify_all();
  }

 private:
  std::mutex mutex_;
  std::condition_variable turn_;
  std::uint64_t next_ = 0, serving_ = 0;
  const std::uint64_t capacity_;
};

// Request counts and per-stage latency percentiles for GET /metrics (the last 10 000 scored
// requests).
class Metrics {
 public:
  void count(const char* what) {
    std::lock_guard lock(mutex_);
    ++counts_[what];
  }
  void record(const Inspection& r, double wall_ms) {
    std::lock_guard lock(mutex_);
    const std::pair<const char*, double> stages[] = {{"localize", r.localize_ms}, {"render", r.render_ms},
                                                     {"score", r.score_ms}, {"request", wall_ms}};
    for (const auto& [stage, ms] : stages) {
      std::deque<double>& v = samples_[stage];
      if (v.size() == kKept) v.pop_front();
      v.push_back(ms);
    }
  }
  json to_json() const {
    std::lock_guard lock(mutex_);
    json j = {{"requests", json::object()}, {"latency_ms", json::object()}};
    for (const auto& [what, n] : counts_) j["requests"][what] = n;
    for (const auto& [stage, v] : samples_) {
      std::vector<double> sorted(v.begin(), v.end());
      std::sort(sorted.begin(), sorted.end());
      j["latency_ms"][stage] = {{"count", sorted.size()},
                                {"p50", nearest_rank(sorted, 0.5)},
                                {"p95", nearest_rank(sorted, 0.95)},
                                {"p99", nearest_rank(sorted, 0.99)}};
    }
    return j;
  }

 private:
  static constexpr std::size_t kKept = 10000;
  mutable std::mutex mutex_;
  std::map<std::string, long> counts_;
  std::map<std::string, std::deque<double>> samples_;
};

struct Served {
  std::string name;  // its folder's name: requests choose a model by it
  std::unique_ptr<Inspector> inspector;
  std::unique_ptr<TicketQueue> queue;  // HTTP: requests to one model run in arrival order
  Metrics metrics;
};

Inspector& inspector_of(Served& m) { return *m.inspector; }

// The model a request names; with one model, a request may name none.
Served* pick(const std::vector<std::unique_ptr<Served>>& models, const std::string& wanted, std::string& error) {
  if (wanted.empty()) {
    if (models.size() == 1) return models.front().get();
    error = "this service holds " + std::to_string(models.size()) + " models: say which (\"model\": NAME)";
    return nullptr;
  }
  std::string names;
  for (const auto& m : models) {
    if (m->name == wanted) return m.get();
    names += (names.empty() ? "" : ", ") + m->name;
  }
  error = "no model named '" + wanted + "' (models: " + names + ")";
  return nullptr;
}

// A file name for the posted bytes that says what they are (the image reader goes by it).
std::string extension_of(const std::string& bytes) {
  if (bytes.rfind("\x89PNG", 0) == 0) return ".png";
  if (bytes.rfind("\xff\xd8", 0) == 0) return ".jpg";
  if (bytes.rfind(std::string_view("II*\0", 4), 0) == 0 || bytes.rfind(std::string_view("MM\0*", 4), 0) == 0) return ".tif";
  return ".png";  // anything else fails to decode, with the reader's message
}

int serve_http(const std::vector<std::unique_ptr<Served>>& models, const std::string& listen, int queue_capacity) {
  const std::size_t colon = listen.rfind(':');
  int port = -1;
  try {
    if (colon != std::string::npos && colon > 0) port = std::stoi(listen.substr(colon + 1));
  } catch (const std::exception&) {
  }
  if (port < 0 || port > 65535) throw Error("serve --listen: '" + listen + "' is not HOST:PORT");
  const std::string host = listen.substr(0, colon);

  const ScratchFolder scratch;

  for (const auto& m : models) m->queue = std::make_unique<TicketQueue>(queue_capacity);
  Metrics metrics;  // over all models
  httplib::Server server;
  // Every model's queue full still leaves threads to answer 503, /health and /metrics.
  const std::size_t threads = models.size() * (std::size_t(queue_capacity) + 1) + 2;
  server.new_task_queue = [threads] { return new httplib::ThreadPool(threads); };
  server.set_payload_max_length(std::size_t(256) << 20);
  // One request per connection: an idle keep-alive connection would hold a worker thread,
  // and /health, /metrics and the 503s need one free.
  server.set_keep_alive_max_count(1);
  const auto reply = [](httplib::Response& res, int status, const json& body) {
    res.status = status;
    res.set_content(json_text(body, -1), "application/json");
  };
  server.Get("/health", [&](const httplib::Request&, httplib::Response& res) {
    json served = json::object();
    for (const auto& m : models) {
      const std::optional<double> t = m->inspector->threshold();
      served[m->name] = {{"threshold", t ? json(*t) : json(nullptr)}};
    }
    reply(res, 200, {{"status", "ok"}, {"version", Inspector::version()}, {"models", served}});
  });
  server.Get("/metrics", [&](const httplib::Request&, httplib::Response& res) {
    json j = metrics.to_json();
    j["models"] = json::object();
    for (const auto& m : models) j["models"][m->name] = m->metrics.to_json();
    reply(res, 200, j);
  });
  server.Post("/detect", [&](const httplib::Request& req, httplib::Response& res) {
    const auto t0 = std::chrono::steady_clock::now();
    metrics.count("received");
    const json id = req.has_param("id") ? json(req.get_param_value("id")) : json(nullptr);
    if (req.body.empty()) {
      metrics.count("bad_request");
      return reply(res, 400, {{"id", id}, {"error", "empty body: POST the image file's bytes"}});
    }
    std::string error;
    Served* model = pick(models, req.has_param("model") ? req.get_param_value("model") : "", error);
    if (!model) {
      metrics.count("bad_request");
      return reply(res, 400, {{"id", id}, {"error", error}});
    }
    if (req.has_param("name") && !safe_name(req.get_param_value("name"))) {
      metrics.count("bad_request");
      return reply(res, 400, {{"id", id}, {"error", "name must be a relative path without . or .."}});
    }
    model->metrics.count("received");
    TicketQueue& queue = *model->queue;
    const std::optional<std::uint64_t> ticket = queue.enter();
    if (!ticket) {
      metrics.count("rejected_busy");
      model->metrics.count("rejected_busy");
      res.set_header("Retry-After", "1");
      return reply(res, 503, {{"id", id}, {"error", "busy: the queue is full, retry later"}});
    }
    struct Leave {  // made before waiting: the turn passes on whatever happens below
      TicketQueue& q;
      ~Leave() { q.leave(); }
    } leave{queue};
    queue.wait_turn(*ticket);
    const std::string name = req.has_param("name") ? req.get_param_value("name") : "request-" + std::to_string(*ticket);
    json out = {{"id", id}};
    try {
      const RequestFile file(scratch.dir() / (model->name + "-" + std::to_string(*ticket) + extension_of(req.body)),
                             req.body);
      const Inspection r = model->inspector->detect(file.path, name);
      const json result = json::parse(r.json);
      for (const auto& [key, value] : result.items()) out[key] = value;
      if (r.scored) {
        const double wall = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        for (Metrics* m : {&metrics, &model->metrics}) m->record(r, wall), m->count("scored");
        return reply(res, 200, out);
      }
      for (Metrics* m : {&metrics, &model->metrics}) m->count("not_scored");
      return reply(res, 422, out);
    } catch (const Error& e) {
      for (Metrics* m : {&metrics, &model->metrics}) m->count("not_scored");
      out["error"] = e.what();
      return reply(res, 422, out);
    }
  });

  const int bound = port == 0 ? server.bind_to_any_port(host) : (server.bind_to_port(host, port) ? port : -1);
  if (bound < 0) throw Error("serve --listen " + listen + ": cannot listen there (in use, or not a local address)");
  install_stop_handlers();
  std::thread watcher([&] {
    while (!g_stop) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    server.stop();  // requests in progress finish; the listener closes
  });
  std::cout << "serve: listening on http://" << host << ":" << bound << std::endl;
  server.listen_after_bind();
  g_stop = true;
  watcher.join();
  spdlog::info("serve: stopped");
  return 0;
}

}  // namespace

void add_serve_verb(CLI::App& app, const GlobalOptions& global, Action& action) {
  struct Opts {
    std::vector<std::string> models;
    std::string listen;
    InspectorOptions inspector;
    std::string out, weights;
    int queue = 16;
  };
  auto o = std::make_shared<Opts>();
  auto* cmd = app.add_subcommand(
      "serve", "Keep a model warm and answer requests: one JSON line per request on stdin, one result line on stdout");
  cmd->add_option("--model", o->models, "model directory written by train; repeat for several (a request names its "
                                        "model by the folder's name)")
      ->required();
  cmd->add_option("--out", o->out, "where per-image files go (maps/, masks/, heatmaps/, overlays/, panels/, renders/); "
                                   "default: none");
  cmd->add_option("--threshold", o->inspector.threshold, "raw anomaly-map threshold (default: the model's)")
      ->check(CLI::PositiveNumber);
  cmd->add_option("--weights", o->weights, "CNN weights file (default: see --version)");
  cmd->add_option("--refine", o->inspector.refine,
                  "photometric pose refinement: auto (where PnP fails or keeps few inliers), always or never")
      ->check(CLI::IsMember({"auto", "always", "never"}));
  cmd->add_option("--listen", o->listen,
                  "serve HTTP on HOST:PORT instead of stdin (port 0: any free one, printed): POST /detect with the "
                  "image's bytes (?id=&name=), GET /health, GET /metrics");
  cmd->add_option("--queue", o->queue, "HTTP requests that may wait behind the one in progress; more get 503")
      ->check(CLI::Range(1, 1000));
  cmd->footer(
      "Request:  {\"image\": \"PATH\" or \"image_base64\": \"...file bytes...\", \"id\": ANY, \"name\": \"NAME\",\n"
      "          \"model\": \"MODEL\"}   (all but the image optional; model, the folder name of a --model,\n"
      "          is needed when there are several)\n"
      "Response: {\"id\": ANY, ...one results.json entry of detect...} or {\"id\": ANY, \"error\": \"...\"}\n"
      "A bad request gets an error line and the service goes on; end of input, SIGTERM or SIGINT end it\n"
      "after the request in progress (exit 0).\n"
      "HTTP (--listen): POST /detect?id=&name=&model= answers 200 with the same fields, 422 when the\n"
      "image could not be scored, 400 for a bad request, 503 when that model's queue is full; requests\n"
      "to one model are scored in arrival order.");
  cmd->callback([o, &global, &action] {
    action = [o, &global] {
      o->inspector.device = global.device;
      o->inspector.weights = o->weights;
      o->inspector.out_dir = o->out;
      std::vector<std::unique_ptr<Served>> models;
      for (const std::string& dir : o->models) {
        auto m = std::make_unique<Served>();
        m->name = fs::absolute(dir).lexically_normal().filename().string();
        if (m->name.empty()) m->name = fs::absolute(dir).lexically_normal().parent_path().filename().string();
        std::string ignored;
        if (pick(models, m->name, ignored)) throw Error(dir + ": a second model named '" + m->name + "' (models are named by their folder)");
        m->inspector = std::make_unique<Inspector>(dir, o->inspector);
        models.push_back(std::move(m));
      }
      if (!o->listen.empty()) return serve_http(models, o->listen, o->queue);
      const ScratchFolder scratch;
      install_stop_handlers();
      spdlog::info("serve: {} model(s) ready, one JSON request per line on stdin", models.size());
      long number = 0, answered = 0;
      const auto handle = [&](const std::string& line) {
        ++number;
        if (line.find_first_not_of(" \t\r") == std::string::npos) return;
        std::cout << json_text(answer(models, scratch, line, number), -1) << std::flush;
        ++answered;
      };
      // Lines are read with poll() and read(): a stop signal that arrives while the service
      // waits for input is seen within 200 ms, never lost between a check and a blocking read.
      std::string pending;
      std::vector<char> chunk(1 << 16);
      for (bool input = true; !g_stop;) {
        if (const std::size_t nl = pending.find('\n'); nl != std::string::npos) {
          const std::string line = pending.substr(0, nl);
          pending.erase(0, nl + 1);
          handle(line);
          continue;
        }
        if (!input) {
          if (!pending.empty()) handle(std::exchange(pending, {}));  // a last line without a newline
          break;
        }
        pollfd in{STDIN_FILENO, POLLIN, 0};
        if (::poll(&in, 1, 200) <= 0) continue;  // timeout or a signal: look at g_stop again
        const ssize_t n = ::read(STDIN_FILENO, chunk.data(), chunk.size());
        if (n > 0) pending.append(chunk.data(), std::size_t(n));
        else if (n == 0 || errno != EINTR) input = false;
      }
      spdlog::info("serve: {} after {} requests", g_stop ? "stopped" : "end of input", answered);
      return 0;
    };
  });
}

}  // namespace splatpose::cli
