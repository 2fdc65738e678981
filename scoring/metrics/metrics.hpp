#pragma once
// Anomaly-detection metrics with the reference semantics SplatPose+ uses (MVTec AD):
// image AUROC, pixel AUROC and AUPRO (MVTec AD), all exact — every distinct score is a curve
// vertex, no threshold grid.
//
// Degenerate input (one class only, no defect region, no normal pixel, NaN scores, sizes that
// disagree) throws splatpose::Error with one line saying what is missing; nothing returns NaN.
// Callers that want "n/a" for such a subset (e.g. a defect type with no masks) catch it.
#include <cstdint>
#include <utility>
#include <vector>

namespace splatpose::metrics {

// A curve as vertex lists, x non-decreasing: FPR/TPR for ROC, FPR/PRO for PRO.
struct Curve {
  std::vector<double> x, y;
};

// ROC AUC, exact; tied scores form one vertex (scikit-learn's roc_auc_score, = the Mann-Whitney
// statistic with ties counted 1/2). labels: 0 = normal, 1 = anomalous (anything else is an Error).
// Error if the inputs are empty, of different lengths, contain NaN, or all labels are one class.
double roc_auc(const std::vector<double>& scores, const std::vector<int>& labels);
// (0,0), then one vertex per distinct score from the highest down, ending at (1,1).
Curve roc_curve(const std::vector<double>& scores, const std::vector<int>& labels);

// Image-level counts at one threshold (score >= threshold = predicted anomalous), and the
// rates derived from them; a rate whose denominator is 0 is NaN (no prediction of that
// class, or no image of it). Error on different lengths, NaN scores or labels other than 0/1.
struct Confusion {
  int tp = 0, fp = 0, tn = 0, fn = 0;
  double precision() const;  // tp / (tp + fp)
  double recall() const;     // tp / (tp + fn)
  double f1() const;         // 2 tp / (2 tp + fp + fn)
};
Confusion confusion_at(const std::vector<double>& scores, const std::vector<int>& labels, double threshold);

// Maps and masks: row-major planes of width x height (224x224 in practice), one per image,
// masks[i] belongs to maps[i]; mask > 0 = defect. Good images have all-zero masks.
struct MapSet {
  int width = 0, height = 0;
  std::vector<std::vector<float>> maps;
  std::vector<std::vector<std::uint8_t>> masks;
};

// ROC AUC over all pixels of all images. Error if no pixel (or every pixel) is a defect.
double pixel_auroc(const MapSet& set);

// AUPRO (MVTec AD reference): ground-truth regions = 8-connected components of each mask;
// at every distinct score t, FPR = normal pixels >= t / all normal pixels and PRO = mean over
// all regions of all images of (region pixels >= t / region size). The curve (0,0), vertices,
// is integrated by trapezoids up to fpr_limit, interpolating linearly at the limit, and the
// area is divided by fpr_limit. Error if there is no region or no normal pixel, or
// fpr_limit is not in (0, 1].
double aupro(const MapSet& set, double fpr_limit = 0.3);
// The FPR/PRO curve cut at fpr_limit: every vertex with FPR <= fpr_limit, then the
// interpolated vertex at exactly fpr_limit if the limit falls between two vertices.
// fpr_limit = 1 gives the whole curve. aupro == curve_area(pro_curve(s, l), l) / l.
Curve pro_curve(const MapSet& set, double fpr_limit = 0.3);

// Everything eval needs from the pixels, from one sort (pixel_auroc + aupro sort twice).
struct PixelMetrics {
  double pixel_auroc = 0, aupro = 0;
  Curve pro;  // pro_curve(set, fpr_limit)
  int regions = 0;
  std::int64_t normal_pixels = 0, defect_pixels = 0;
};
PixelMetrics pixel_metrics(const MapSet& set, double fpr_limit = 0.3);

// Trapezoid area under `c` from its first vertex to x_limit, interpolating linearly where the
// limit falls between vertices (the MVTec reference's trapezoid with x_max). Not divided by
// the limit. Error if x decreases or the sizes differ.
double curve_area(const Curve& c, double x_limit = 1.0);

// Min-max normalisation over all maps of an object at once, as the reference does:
// v = (v - min) / (max - min) in float. Returns (min, max) from before. If max == min every
// value becomes 0. Error if there is no value or a value is NaN or infinite.
std::pair<float, float> normalize_min_max(std::vector<std::vector<float>>& maps);

}  // namespace splatpose::metrics
