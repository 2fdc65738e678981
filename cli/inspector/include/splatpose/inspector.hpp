#pragma once
// splatpose as a library: open a trained model once, then score images one after another
// with the device, pipelines, matcher index and model kept warm.
//
//   splatpose::Inspector inspector("MODEL");
//   splatpose::Inspection r = inspector.detect("part.png");
//   if (r.scored && r.pred_label.value_or(false)) reject();
//
// The header needs nothing but the standard library (no Vulkan, OpenCV or JSON types).
// Errors opening a model or the device are std::runtime_error with one line naming the file
// and the problem; an image that cannot be scored is a result with `error`, never a throw.
// Thread-compatible: one Inspector per thread (each holds its own Vulkan device context).
#include <array>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#if defined(SPLATPOSE_INSPECTOR_BUILD)
#define SPLATPOSE_API __attribute__((visibility("default")))
#else
#define SPLATPOSE_API
#endif

namespace splatpose {

struct InspectorOptions {
  std::string device;                 // Vulkan device index or name substring; empty: discrete > integrated > CPU
  std::filesystem::path weights;      // CNN weights; empty: the default search (splatpose --version)
  std::optional<double> threshold;    // raw threshold instead of the model's
  // Where detect() writes the per-image files (maps/, masks/, heatmaps/, overlays/,
  // panels/, renders/, as the detect verb does); empty: no files.
  std::filesystem::path out_dir;
  // Photometric pose refinement, as detect's --refine: "auto" (where feature matching
  // fails or keeps few inliers), "always" or "never". Refined poses are not bit-for-bit
  // repeatable (the device sums gradients in no fixed order); "never" is.
  std::string refine = "auto";
};

struct Inspection {
  std::string name;
  bool scored = false;
  std::string error;                  // why not scored (unreadable image, other aspect ratio, ...)
  double raw_score = 0;               // the anomaly map's maximum
  std::optional<double> pred_score;   // 0..1, the threshold at 0.5; absent without a threshold
  std::optional<bool> pred_label;     // raw_score >= threshold
  std::string pose_status;            // "pnp", "refined", "fallback" or "failed"
  std::array<double, 16> cam_from_world{};  // row-major 4x4, OpenCV/COLMAP axes
  int map_width = 0, map_height = 0;
  std::vector<float> anomaly_map;     // row-major; pred_score units (0.5 = threshold) or raw without one
  double localize_ms = 0, render_ms = 0, score_ms = 0, total_ms = 0;
  std::string json;                   // the same result as one results.json entry (one line)
};

class SPLATPOSE_API Inspector {
 public:
  explicit Inspector(const std::filesystem::path& model_dir, const InspectorOptions& options = {});
  ~Inspector();
  Inspector(Inspector&&) noexcept;
  Inspector& operator=(Inspector&&) noexcept;
  Inspector(const Inspector&) = delete;
  Inspector& operator=(const Inspector&) = delete;

  // `name` labels the result and its files (default: the file name).
  Inspection detect(const std::filesystem::path& image, const std::string& name = {});
  std::optional<double> threshold() const;

  static std::string version();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace splatpose
