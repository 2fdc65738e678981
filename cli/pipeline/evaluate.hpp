#pragma once
// eval: detect over OBJ/test, min-max normalise the maps over the object (as the reference
// code does), then image AUROC, pixel AUROC and AUPRO against OBJ/ground_truth, overall
// and per defect type (each type with the good images). A folder of objects gives the
// per-object table and the mean (the paper's Table 1).
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "engine/dataset/madsim.hpp"
#include "engine/vk/context.hpp"
#include "cli/pipeline/detector.hpp"

namespace splatpose::pipeline {

inline constexpr int kMapSize = 224;

struct EvalOptions {
  std::filesystem::path data, model, out;
  DetectorOptions detector;
  std::optional<int> limit_per_type;   // the first N queries of each type (quick runs)
  int report_examples = 6;             // worst false positives / negatives shown in the report
};

struct EvalSummary {
  std::string object;
  double image_auroc = 0, pixel_auroc = 0, aupro = 0;
  int num_images = 0;
  std::filesystem::path metrics_json, report_html;
};

// A query's ground-truth mask at kMapSize x kMapSize (undistorted as its image is, nearest
// neighbour, > 0 = defect); all zero for a good query.
std::vector<std::uint8_t> mask_224(const MadSimObject& object, const QueryImage& q);

// OUT/metrics.json, OUT/scores.csv, OUT/maps/<name>.exr (normalised 224x224 maps),
// OUT/{heatmaps,overlays,masks,renders}/<name>.png, OUT/report.html.
EvalSummary evaluate_object(const gpu::Context& ctx, const EvalOptions& options);

// DATA holds several objects (folders with transforms.json) and MODEL one model per object
// (MODEL/<object>/): OUT/<object>/ as above, OUT/metrics.json with every object and the mean,
// OUT/table.md.
std::vector<EvalSummary> evaluate_objects(const gpu::Context& ctx, const EvalOptions& options);

// True when `data` is a single object (has transforms.json or transforms_train.json).
bool is_single_object(const std::filesystem::path& data);

}  // namespace splatpose::pipeline
