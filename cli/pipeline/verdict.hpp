#pragma once
// One image's verdict in the anomaly-detection ecosystem's terms (anomalib's): raw_score is
// the anomaly map's maximum; pred_score rescales it so that the model's threshold is 0.5;
// pred_label and pred_mask are raw >= threshold. detect, eval and the report all score
// through this, so the same image gets the same pred_score everywhere.
#include <algorithm>

namespace splatpose::pipeline {

struct ScoreScale {
  double threshold = 0;  // raw units
  double span = 1;       // raw units per unit of pred_score

  // The map's values rescaled, unclamped (maps keep their full range).
  double normalised(double raw) const { return 0.5 + (raw - threshold) / span; }
  double pred_score(double raw) const { return std::clamp(normalised(raw), 0.0, 1.0); }
  bool anomalous(double raw) const { return raw >= threshold; }
};

// The span train stores (and the one a --threshold override gets): a raw score of 0 (query
// and render alike) maps to 0, the threshold to 0.5 and twice the threshold to 1.
inline double default_score_span(double threshold) { return threshold > 0 ? 2.0 * threshold : 1.0; }

}  // namespace splatpose::pipeline
