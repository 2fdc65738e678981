#pragma once
// `splatpose synth`: one synthetic MAD-Sim-style object (LEGO-like toy) from a seed.
//
// Writes, under `out`:
//   transforms.json                 the reference rig (Blender camera-to-world, "w", "h")
//   train/good/{i}.png              reference views
//   test/{good,Burrs,Missing,Stains}/{n}.png           queries at random off-rig poses
//   ground_truth/{Burrs,Missing,Stains}/{n}_mask.png   0/255, the pixels the defect changes
//   ground_truth/query_poses.json   true query poses (transforms.json schema); for scoring
//                                   localisation only, never an input of train/localize/detect
//   ground_truth/clean/{good,Burrs,Missing,Stains}/{n}.png   with clean_twins: each query
//                                   rendered at its pose without its defect; a study output
//                                   (eval --against), never an input of train/localize/detect
//   contact_sheet.png               references, queries and masks at a glance
//   synth.json                      what was made (seed, shape, parts, defect sizes)
// The object is made in a sibling temporary folder and renamed to `out` when complete.
// `out` must be absent, empty, or an earlier synth output (which is replaced).
// Output is a function of the options alone (not of `threads`): same seed, same bytes.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

namespace splatpose::synth {

struct SynthOptions {
  std::filesystem::path out;
  std::uint64_t seed = 0;
  std::string preset = "tiny";  // "tiny": 96 px, 40 references, 8 queries per type
                                // "madsim": 800 px, 210 references, 75 queries per type
  std::optional<int> size;      // image side in px (>= 16), overrides the preset
  std::optional<int> views;     // reference views (1..210), evenly spread over the rig
  std::optional<int> queries;   // queries per type (>= 0)
  std::string shape;            // "animal", "vehicle", "robot", "building", "sculpture"; empty: from the seed
  std::string rig = "sphere";   // "sphere" (MAD-Sim's) or "hemisphere" (upper half only), see plan.hpp
  bool clean_twins = false;     // also write ground_truth/clean/ (see above)
  float specular = 1.0f;        // scales every material's highlight (0: matte Lambertian plastic), for studies
  int threads = 0;              // 0 = hardware concurrency
  std::function<void(int done, int total)> progress;  // called from worker threads, serialised
};

struct DefectRecord {
  std::string name;       // "test/Burrs/3.png"
  std::string type;
  double fraction = 0;    // mask pixels / image pixels
  int attempts = 1;       // draws until the defect was visible and small enough
  double visibility = 0;  // mean CIEDE2000 against its clean twin over the mask
};

// A defect whose mean CIEDE2000 against the same view without it, over its mask, is
// below this is redrawn (assets/synth/visibility.hpp).
inline constexpr double kMinDefectVisibility = 2.0;

struct SynthSummary {
  std::filesystem::path out;
  std::filesystem::path contact_sheet;
  int references = 0;
  int queries = 0;        // all types together, good included
  int size = 0;
  std::string shape;
  int parts = 0;
  int colours = 0;
  double rig_radius = 0;
  double seconds = 0;
  std::vector<DefectRecord> defects;  // one per defective query, in file order
};

// Names accepted by SynthOptions::shape and presets by SynthOptions::preset.
const std::vector<std::string>& synth_rigs();  // accepted by SynthOptions::rig
const std::vector<std::string>& synth_shapes();
const std::vector<std::string>& synth_presets();

// Throws splatpose::Error for bad options (unknown preset or shape, size < 16, views
// outside 1..210, negative queries, unusable out) and for I/O failures.
SynthSummary generate_object(const SynthOptions& options);

}  // namespace splatpose::synth
