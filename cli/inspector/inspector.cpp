#include "splatpose/inspector.hpp"

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include "cli/pipeline/detector.hpp"
#include "cli/pipeline/results_json.hpp"
#include "engine/core/error.hpp"
#include "engine/core/json_text.hpp"
#include "engine/vk/context.hpp"

namespace splatpose {

// The library's log goes to stderr: a program's stdout is its own. (The CLI, which links
// these objects too, has set its logger already.)
static bool log_to_stderr() {
  static const bool once = [] {
    if (!spdlog::get("splatpose")) spdlog::set_default_logger(spdlog::stderr_color_mt("splatpose"));
    return true;
  }();
  return once;
}

struct Inspector::Impl {
  Impl(const std::filesystem::path& model_dir, const InspectorOptions& o)
      : logging(log_to_stderr()), options(o), ctx(context_options(o)), detector(ctx, model_dir, detector_options(o)) {}

  static gpu::ContextOptions context_options(const InspectorOptions& o) {
    gpu::ContextOptions c;
    c.device = o.device;
    return c;
  }
  static pipeline::DetectorOptions detector_options(const InspectorOptions& o) {
    pipeline::DetectorOptions d;
    d.weights = o.weights;
    d.threshold = o.threshold;
    const auto mode = pipeline::parse_refine_mode(o.refine);
    if (!mode) throw splatpose::Error("InspectorOptions::refine is '" + o.refine + "' (auto, always or never)");
    d.refine = *mode;
    return d;
  }

  bool logging;
  InspectorOptions options;
  gpu::Context ctx;
  pipeline::Detector detector;
};

Inspector::Inspector(const std::filesystem::path& model_dir, const InspectorOptions& options)
    : impl_(std::make_unique<Impl>(model_dir, options)) {}
Inspector::~Inspector() = default;
Inspector::Inspector(Inspector&&) noexcept = default;
Inspector& Inspector::operator=(Inspector&&) noexcept = default;

std::optional<double> Inspector::threshold() const { return impl_->detector.threshold(); }

std::string Inspector::version() { return SPLATPOSE_VERSION; }

Inspection Inspector::detect(const std::filesystem::path& image, const std::string& name) {
  const pipeline::Detection d = impl_->detector.detect_one(image, name.empty() ? image.filename().string() : name);
  const std::optional<pipeline::ScoreScale> scale = impl_->detector.scale();
  pipeline::DetectionFiles files;
  if (!impl_->options.out_dir.empty()) files = pipeline::write_detection_images(impl_->options.out_dir, d, scale);
  Inspection r;
  r.name = d.name;
  r.scored = d.scored;
  r.error = d.error;
  r.pose_status = d.pose.status;
  const Eigen::Matrix4d m = d.pose.cam_from_world.matrix();
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) r.cam_from_world[std::size_t(4 * i + j)] = m(i, j);
  if (d.scored) {
    r.raw_score = d.map.score;
    if (scale) {
      r.pred_score = scale->pred_score(d.map.score);
      r.pred_label = scale->anomalous(d.map.score);
    }
    r.map_width = d.map.width;
    r.map_height = d.map.height;
    r.anomaly_map = pipeline::map_in_output_units(d.map, scale);
  }
  r.localize_ms = d.localize_ms;
  r.render_ms = d.render_ms;
  r.score_ms = d.score_ms;
  r.total_ms = d.total_ms;
  std::string line = json_text(pipeline::detection_json(d, scale, files, impl_->options.out_dir), -1);
  line.pop_back();  // the newline
  r.json = std::move(line);
  return r;
}

}  // namespace splatpose
