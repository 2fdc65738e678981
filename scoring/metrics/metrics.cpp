#include "scoring/metrics/metrics.hpp"

#include <opencv2/imgproc.hpp>
#include <sys/mman.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdlib>
#include <new>
#include <limits>
#include <memory>
#include <string>
#include <tuple>

#include "engine/core/error.hpp"

namespace splatpose::metrics {
namespace {

// ---- ROC from score groups ---------------------------------------------------------------
// Both ROC functions reduce the input to groups of equal score, highest first, each with its
// count of normal and anomalous samples. Integer sums keep the AUC exact up to the final division.
struct RocAccumulator {
  std::uint64_t fp = 0, tp = 0;
  std::uint64_t area2 = 0;  // 2 * (sum over groups of negatives x positives ranked above, ties 1/2)

  void add_group(std::uint64_t negatives, std::uint64_t positives) {
    area2 += negatives * (2 * tp + positives);
    fp += negatives;
    tp += positives;
  }
  double auc() const { return static_cast<double>(area2) / (2.0 * double(fp) * double(tp)); }
};

void check_both_classes(const char* what, std::uint64_t negatives, std::uint64_t positives,
                        const char* negative_name, const char* positive_name) {
  if (negatives == 0 || positives == 0)
    throw Error(std::string(what) + ": all " + std::to_string(negatives + positives) + " samples are " +
                (negatives == 0 ? positive_name : negative_name) + "; ROC AUC needs both classes");
}

// (score, label) pairs sorted by score, highest first; validates the input.
std::vector<std::pair<double, int>> sorted_samples(const std::vector<double>& scores,
                                                   const std::vector<int>& labels) {
  if (scores.size() != labels.size())
    throw Error("roc: " + std::to_string(scores.size()) + " scores but " + std::to_string(labels.size()) +
                " labels");
  if (scores.empty()) throw Error("roc: no scores");
  std::vector<std::pair<double, int>> samples(scores.size());
  for (std::size_t i = 0; i < scores.size(); ++i) {
    if (std::isnan(scores[i])) throw Error("roc: score " + std::to_string(i) + " is NaN");
    if (labels[i] != 0 && labels[i] != 1)
      throw Error("roc: label " + std::to_string(i) + " is " + std::to_string(labels[i]) + ", not 0 or 1");
    samples[i] = {scores[i], labels[i]};
  }
  std::sort(samples.begin(), samples.end(), [](const auto& a, const auto& b) { return a.first > b.first; });
  return samples;
}

// Calls visit(negatives, positives) once per distinct score, highest first.
template <class Visit>
void for_each_group(const std::vector<std::pair<double, int>>& samples, Visit&& visit) {
  for (std::size_t i = 0; i < samples.size();) {
    std::uint64_t neg = 0, pos = 0;
    const double s = samples[i].first;
    for (; i < samples.size() && samples[i].first == s; ++i) (samples[i].second ? pos : neg) += 1;
    visit(neg, pos);
  }
}

void class_counts(const std::vector<std::pair<double, int>>& samples, std::uint64_t& neg, std::uint64_t& pos) {
  neg = pos = 0;
  for (const auto& s : samples) (s.second ? pos : neg) += 1;
}

// ---- Pixels: radix-sorted score keys ---------------------------------------------------------
// Order-preserving float -> uint32 (a > b as floats iff key(a) > key(b)); -0 and +0 share a key.
std::uint32_t ordered_key(float f) {
  if (f == 0.0f) f = 0.0f;
  const auto b = std::bit_cast<std::uint32_t>(f);
  return (b & 0x80000000u) ? ~b : (b | 0x80000000u);
}

// Uninitialised storage: at eval scale the arrays are 60 MB and more, and zero-filling them
// (plus the page faults) cost as much as sorting them.
// Large ones ask for transparent huge pages: 4 KB page faults were a fifth of the run time.
struct FreeDeleter {
  void operator()(void* p) const { std::free(p); }
};
template <class T>
struct Array {
  std::unique_ptr<T[], FreeDeleter> data;
  std::size_t size = 0;
  explicit Array(std::size_t n = 0) : size(n) {
    constexpr std::size_t kHuge = std::size_t(2) << 20;
    const std::size_t bytes = std::max<std::size_t>(n * sizeof(T), 1);
    void* p = bytes >= kHuge ? std::aligned_alloc(kHuge, (bytes + kHuge - 1) / kHuge * kHuge) : std::malloc(bytes);
    if (!p) throw std::bad_alloc();
#ifdef MADV_HUGEPAGE
    if (bytes >= kHuge) madvise(p, bytes, MADV_HUGEPAGE);
#endif
    data.reset(static_cast<T*>(p));
  }
  T* begin() const { return data.get(); }
  T* end() const { return data.get() + size; }
  T& operator[](std::size_t i) const { return data[i]; }
};

// The score key of a sorted element: a whole uint32, or the high word of a uint64 whose low
// word is a payload (the region number).
constexpr std::uint32_t key_of(std::uint32_t v) { return v; }
constexpr std::uint32_t key_of(std::uint64_t v) { return std::uint32_t(v >> 32); }

// LSD radix sort by key_of in three 11/11/10-bit digits. The digit histograms are filled while
// the keys are written (one read pass fewer); a pass whose digit is the same for every element
// is skipped (normalised scores share their top bits).
constexpr int kShift[3] = {0, 11, 22};
constexpr std::uint32_t kMask[3] = {0x7ff, 0x7ff, 0x3ff};
struct Histograms {
  std::array<std::array<std::uint32_t, 2048>, 3> count{};  // 24 KB: stays in L1
  void add(std::uint32_t key) {
    for (int p = 0; p < 3; ++p) ++count[p][(key >> kShift[p]) & kMask[p]];
  }
};

template <class T>
void radix_sort(Array<T>& v, Histograms& h) {
  Array<T> tmp;
  for (int p = 0; p < 3; ++p) {
    auto& c = h.count[p];
    if (std::find(c.begin(), c.end(), std::uint32_t(v.size)) != c.end()) continue;
    if (tmp.size != v.size) tmp = Array<T>(v.size);
    std::uint32_t sum = 0;
    for (auto& x : c) sum += std::exchange(x, sum);
    for (const T x : v) tmp[c[(key_of(x) >> kShift[p]) & kMask[p]]++] = x;
    std::swap(v, tmp);
  }
}

void check_set(const MapSet& set) {
  if (set.width <= 0 || set.height <= 0)
    throw Error("pixel metrics: map size " + std::to_string(set.width) + "x" + std::to_string(set.height));
  if (set.maps.size() != set.masks.size())
    throw Error("pixel metrics: " + std::to_string(set.maps.size()) + " maps but " +
                std::to_string(set.masks.size()) + " masks");
  if (set.maps.empty()) throw Error("pixel metrics: no images");
  const std::size_t plane = std::size_t(set.width) * std::size_t(set.height);
  if (plane * set.maps.size() >= (std::size_t(1) << 31))
    throw Error("pixel metrics: more than 2^31 pixels");
  const std::string expected = ", expected " + std::to_string(set.width) + "x" + std::to_string(set.height);
  for (std::size_t i = 0; i < set.maps.size(); ++i) {
    if (set.maps[i].size() != plane)
      throw Error("pixel metrics: map " + std::to_string(i) + " has " + std::to_string(set.maps[i].size()) +
                  " values" + expected);
    if (set.masks[i].size() != plane)
      throw Error("pixel metrics: mask " + std::to_string(i) + " has " + std::to_string(set.masks[i].size()) +
                  " values" + expected);
  }
}

// Every pixel's score key, sorted, normal and defect pixels apart (defect pixels, usually a few
// percent, carry their region; normal ones need only the key, half the memory traffic).
struct SortedPixels {
  Array<std::uint32_t> normal;             // keys, ascending
  Array<std::uint64_t> defect;             // key << 32 | region (1..R), ascending by key
  std::vector<std::uint32_t> region_size;  // [0] unused; regions numbered across all images
};

SortedPixels sort_pixels(const MapSet& set) {
  check_set(set);
  const std::size_t plane = std::size_t(set.width) * std::size_t(set.height);
  std::size_t defects = 0;
  for (const auto& mask : set.masks)
    defects += std::size_t(std::count_if(mask.begin(), mask.end(), [](std::uint8_t m) { return m > 0; }));
  SortedPixels out{Array<std::uint32_t>(plane * set.maps.size() - defects), Array<std::uint64_t>(defects), {0}};
  Histograms normal_hist, defect_hist;
  std::size_t ni = 0, di = 0;
  cv::Mat binary(set.height, set.width, CV_8U), labels;
  const auto key = [&](std::size_t i, float v) {
    if (std::isnan(v)) throw Error("pixel metrics: map " + std::to_string(i) + " has a NaN value");
    return ordered_key(v);
  };
  for (std::size_t i = 0; i < set.maps.size(); ++i) {
    const auto& mask = set.masks[i];
    const auto& map = set.maps[i];
    if (std::none_of(mask.begin(), mask.end(), [](std::uint8_t m) { return m > 0; })) {
      for (std::size_t p = 0; p < plane; ++p) {
        const std::uint32_t k = key(i, map[p]);
        out.normal[ni++] = k;
        normal_hist.add(k);
      }
      continue;
    }
    for (std::size_t p = 0; p < plane; ++p) binary.data[p] = mask[p] > 0 ? 1 : 0;
    const int n = cv::connectedComponents(binary, labels, 8, CV_32S);
    const auto first = static_cast<std::uint32_t>(out.region_size.size()) - 1;  // this image's label 1 is first + 1
    out.region_size.resize(out.region_size.size() + std::size_t(n - 1), 0);
    const int* label = labels.ptr<int>();
    for (std::size_t p = 0; p < plane; ++p) {
      const std::uint32_t k = key(i, map[p]);
      if (label[p] == 0) {
        out.normal[ni++] = k;
        normal_hist.add(k);
      } else {
        const std::uint32_t region = first + std::uint32_t(label[p]);
        ++out.region_size[region];
        out.defect[di++] = (std::uint64_t(k) << 32) | region;
        defect_hist.add(k);
      }
    }
  }
  radix_sort(out.normal, normal_hist);
  radix_sort(out.defect, defect_hist);
  return out;
}

// Calls visit(negatives, first, last) once per distinct score, highest first, while it returns
// true: `negatives` normal pixels have that score, and the defect pixels [first, last).
template <class Visit>
void for_each_pixel_group(const SortedPixels& px, Visit&& visit) {
  std::size_t n = px.normal.size, d = px.defect.size;
  while (n > 0 || d > 0) {
    const std::uint32_t k = std::max(n > 0 ? px.normal[n - 1] : 0u, d > 0 ? key_of(px.defect[d - 1]) : 0u);
    const std::size_t n_end = n, d_end = d;
    while (n > 0 && px.normal[n - 1] == k) --n;
    while (d > 0 && key_of(px.defect[d - 1]) == k) --d;
    if (!visit(std::uint64_t(n_end - n), d, d_end)) return;
  }
}

double pixel_auroc_sorted(const SortedPixels& px) {
  check_both_classes("pixel AUROC", px.normal.size, px.defect.size, "normal (no defect pixel in any mask)",
                     "defect pixels");
  RocAccumulator roc;
  for_each_pixel_group(px, [&](std::uint64_t negatives, std::size_t b, std::size_t e) {
    roc.add_group(negatives, e - b);
    return true;
  });
  return roc.auc();
}

void check_limit(double fpr_limit) {
  if (!(fpr_limit > 0.0 && fpr_limit <= 1.0))
    throw Error("AUPRO: FPR limit " + std::to_string(fpr_limit) + " is not in (0, 1]");
}

// Trapezoids from the first vertex up to a limit, interpolating at the limit; optionally
// records the vertices it used (the cut curve).
class LimitedArea {
 public:
  LimitedArea(double limit, Curve* record) : limit_(limit), record_(record) {}

  // Feeds the next vertex; returns false once the limit is passed (later vertices are ignored).
  bool add(double x, double y) {
    if (done_) return false;
    if (!has_prev_) {
      has_prev_ = true;
      if (x > limit_) return done_ = true, false;
      return keep(x, y), true;
    }
    if (x <= limit_) {
      area_ += 0.5 * (y + py_) * (x - px_);
      return keep(x, y), true;
    }
    if (px_ < limit_) {  // the segment crosses the limit: cut it there
      const double yl = py_ + (y - py_) * (limit_ - px_) / (x - px_);
      area_ += 0.5 * (yl + py_) * (limit_ - px_);
      keep(limit_, yl);
    }
    done_ = true;
    return false;
  }
  double area() const { return area_; }
  std::size_t vertices() const { return kept_; }

 private:
  void keep(double x, double y) {
    px_ = x;
    py_ = y;
    ++kept_;
    if (record_) record_->x.push_back(x), record_->y.push_back(y);
  }
  double limit_;
  Curve* record_;
  bool has_prev_ = false, done_ = false;
  double px_ = 0, py_ = 0, area_ = 0;
  std::size_t kept_ = 0;
};

// The PRO curve walk over sorted pixels: feeds (0,0) and every (FPR, PRO) vertex to `area`
// until it has passed its limit.
void pro_walk(const SortedPixels& px, LimitedArea& area) {
  const std::size_t regions = px.region_size.size() - 1;
  if (regions == 0) throw Error("AUPRO: no defect region in any mask; PRO needs at least one");
  if (px.normal.size == 0) throw Error("AUPRO: every pixel is a defect; FPR needs normal pixels");
  std::vector<double> weight(px.region_size.size(), 0.0);  // 1 / region size
  for (std::size_t r = 1; r <= regions; ++r) weight[r] = 1.0 / px.region_size[r];
  if (!area.add(0.0, 0.0)) return;
  std::uint64_t fp = 0;
  double sum = 0, compensation = 0;  // Neumaier sum of region overlaps (millions of small terms)
  for_each_pixel_group(px, [&](std::uint64_t negatives, std::size_t b, std::size_t e) {
    fp += negatives;
    for (std::size_t i = b; i < e; ++i) {
      const double w = weight[px.defect[i] & 0xffffffffu], t = sum + w;
      compensation += std::abs(sum) >= w ? (sum - t) + w : (w - t) + sum;
      sum = t;
    }
    const double fpr = double(fp) / double(px.normal.size);
    // Once every defect pixel is in, PRO is exactly 1 (the reference clips to 1 instead).
    const double pro = b == 0 ? 1.0 : std::min(1.0, (sum + compensation) / double(regions));
    return area.add(fpr, pro);
  });
}

}  // namespace

double roc_auc(const std::vector<double>& scores, const std::vector<int>& labels) {
  const auto samples = sorted_samples(scores, labels);
  std::uint64_t neg, pos;
  class_counts(samples, neg, pos);
  check_both_classes("ROC AUC", neg, pos, "normal (label 0)", "anomalous (label 1)");
  RocAccumulator roc;
  for_each_group(samples, [&](std::uint64_t n, std::uint64_t p) { roc.add_group(n, p); });
  return roc.auc();
}

Curve roc_curve(const std::vector<double>& scores, const std::vector<int>& labels) {
  const auto samples = sorted_samples(scores, labels);
  std::uint64_t neg, pos;
  class_counts(samples, neg, pos);
  check_both_classes("ROC curve", neg, pos, "normal (label 0)", "anomalous (label 1)");
  Curve c{{0.0}, {0.0}};
  std::uint64_t fp = 0, tp = 0;
  for_each_group(samples, [&](std::uint64_t n, std::uint64_t p) {
    fp += n;
    tp += p;
    c.x.push_back(double(fp) / double(neg));
    c.y.push_back(double(tp) / double(pos));
  });
  return c;
}

double pixel_auroc(const MapSet& set) { return pixel_auroc_sorted(sort_pixels(set)); }

double aupro(const MapSet& set, double fpr_limit) {
  check_limit(fpr_limit);
  const auto px = sort_pixels(set);
  LimitedArea area(fpr_limit, nullptr);
  pro_walk(px, area);
  return area.area() / fpr_limit;
}

// The cut PRO curve and its area. Walks twice: once to count the vertices (millions at eval
// scale), then into exactly reserved vectors (growing them cost more than the walk).
std::pair<Curve, double> pro_curve_sorted(const SortedPixels& px, double fpr_limit) {
  LimitedArea count(fpr_limit, nullptr);
  pro_walk(px, count);
  Curve c;
  c.x.reserve(count.vertices());
  c.y.reserve(count.vertices());
  LimitedArea area(fpr_limit, &c);
  pro_walk(px, area);
  return {std::move(c), area.area()};
}

Curve pro_curve(const MapSet& set, double fpr_limit) {
  check_limit(fpr_limit);
  return pro_curve_sorted(sort_pixels(set), fpr_limit).first;
}

PixelMetrics pixel_metrics(const MapSet& set, double fpr_limit) {
  check_limit(fpr_limit);
  const auto px = sort_pixels(set);
  PixelMetrics m;
  m.pixel_auroc = pixel_auroc_sorted(px);
  double area = 0;
  std::tie(m.pro, area) = pro_curve_sorted(px, fpr_limit);
  m.aupro = area / fpr_limit;
  m.regions = static_cast<int>(px.region_size.size() - 1);
  m.normal_pixels = static_cast<std::int64_t>(px.normal.size);
  m.defect_pixels = static_cast<std::int64_t>(px.defect.size);
  return m;
}

double curve_area(const Curve& c, double x_limit) {
  if (c.x.size() != c.y.size())
    throw Error("curve: " + std::to_string(c.x.size()) + " x values but " + std::to_string(c.y.size()) + " y values");
  LimitedArea area(x_limit, nullptr);
  for (std::size_t i = 0; i < c.x.size(); ++i) {
    if (i > 0 && c.x[i] < c.x[i - 1]) throw Error("curve: x decreases at vertex " + std::to_string(i));
    if (!area.add(c.x[i], c.y[i])) break;
  }
  return area.area();
}

std::pair<float, float> normalize_min_max(std::vector<std::vector<float>>& maps) {
  float lo = std::numeric_limits<float>::infinity(), hi = -lo;
  std::size_t count = 0;
  for (std::size_t i = 0; i < maps.size(); ++i) {
    for (const float v : maps[i]) {
      if (!std::isfinite(v)) throw Error("normalize: map " + std::to_string(i) + " has a NaN or infinite value");
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
    count += maps[i].size();
  }
  if (count == 0) throw Error("normalize: no values");
  const float range = hi - lo;
  if (std::isfinite(range)) {
    for (auto& map : maps)
      for (float& v : map) v = range > 0 ? (v - lo) / range : 0.0f;
  } else {  // hi - lo overflows float: same formula in double
    const double dr = double(hi) - double(lo);
    for (auto& map : maps)
      for (float& v : map) v = static_cast<float>((double(v) - lo) / dr);
  }
  return {lo, hi};
}

static double ratio(int num, int den) { return den > 0 ? double(num) / den : std::numeric_limits<double>::quiet_NaN(); }

double Confusion::precision() const { return ratio(tp, tp + fp); }
double Confusion::recall() const { return ratio(tp, tp + fn); }
double Confusion::f1() const { return ratio(2 * tp, 2 * tp + fp + fn); }

Confusion confusion_at(const std::vector<double>& scores, const std::vector<int>& labels, double threshold) {
  if (scores.size() != labels.size()) throw Error("confusion: " + std::to_string(scores.size()) + " scores but " +
                                                  std::to_string(labels.size()) + " labels");
  Confusion c;
  for (std::size_t i = 0; i < scores.size(); ++i) {
    if (std::isnan(scores[i])) throw Error("confusion: score " + std::to_string(i) + " is NaN");
    if (labels[i] != 0 && labels[i] != 1) throw Error("confusion: label " + std::to_string(i) + " is not 0 or 1");
    const bool predicted = scores[i] >= threshold;
    if (labels[i]) (predicted ? c.tp : c.fn)++;
    else (predicted ? c.fp : c.tn)++;
  }
  return c;
}

}  // namespace splatpose::metrics
