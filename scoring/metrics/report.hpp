#pragma once
// The report of eval a person opens: one HTML file (no scripts, no external styles; curves as
// inline SVG) that refers to the per-image PNGs by paths relative to its own folder.
#include <array>
#include <cmath>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "scoring/metrics/metrics.hpp"

namespace splatpose::metrics {

struct ReportImage {
  std::string name, type;  // e.g. "test/Burrs/3.png", "Burrs" ("good" for good images)
  double score = 0;        // image score shown; score >= threshold means "anomalous"
  double raw = NAN;        // what the worst cases are ranked by (a clamped score ties); NaN: score
  int label = 0;           // 0 = good, 1 = defective
  // Relative to the report's folder; empty = no such image (shown as "-").
  std::filesystem::path query_png, render_png, heatmap_png, overlay_png;
  std::filesystem::path panel_png;  // one picture of all of them; the worst cases show it instead
};

struct ReportData {
  std::string object;
  double image_auroc = 0, pixel_auroc = 0, aupro = 0;  // NaN is shown as "n/a"
  Curve roc, pro;                                      // roc_curve(...), pro_curve(...)
  std::map<std::string, std::array<double, 3>> per_type;  // type -> {image AUROC, pixel AUROC, AUPRO}
  std::vector<ReportImage> images;                        // every test image
  double threshold = 0;                                   // NaN: no threshold known
  int worst_count = 6;  // how many false positives / false negatives to show
  // Camera centres in world coordinates (z up): the references the model was trained from
  // and each query where it was localised (status "pnp", "fallback", "given"); drawn from
  // above and from the side. Empty: no rig plot.
  struct Camera {
    std::array<double, 3> centre;
    std::string kind;  // "reference" or the query's pose status
  };
  std::vector<Camera> cameras;
};

// Writes the report atomically: the metrics table (overall and per type), the ROC and PRO
// curves and a histogram of the scores of good and defective images with the threshold
// (inline SVG), the worst false positives (highest-scored good images) and false
// negatives (lowest-scored defective images) with their panel, else their
// query/render/heatmap/overlay images,
// and a table of all images. Error naming `path` if an image path is absolute or names a file
// that does not exist beside the report (write the images first), or a curve is malformed.
void write_report_html(const std::filesystem::path& path, const ReportData& data);

// detect --report: one HTML page over a batch without ground truth: counts, a histogram
// of the scores against the threshold, and every image by score with its panel. Paths
// relative to the report's folder; Error naming `path` when a panel is absolute or missing.
struct BatchImage {
  std::string name;
  std::optional<double> score;      // absent: not scored (`error` says why)
  std::optional<bool> anomalous;    // absent: no threshold
  std::string error;
  std::filesystem::path panel_png;  // empty: none
  double raw = NAN;                 // the ranking when `score` is clamped (ties); NaN: score
};
struct BatchReport {
  std::string model;
  double threshold = 0;  // in the scores' units; NaN: none
  std::vector<BatchImage> images;
};
void write_batch_report_html(const std::filesystem::path& path, const BatchReport& data);

// A standalone SVG of one or more series against a shared x (e.g. training loss and PSNR
// against the iteration), one panel per series, each y axis scaled to its data. Written
// atomically; Error naming `path` when a series is empty or its length differs from x's.
struct Series {
  std::string name;
  std::vector<double> y;
};
void write_series_svg(const std::filesystem::path& path, const std::string& title, const std::string& x_label,
                      const std::vector<double>& x, const std::vector<Series>& series);

}  // namespace splatpose::metrics
