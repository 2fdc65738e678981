// Metrics against hand-computed cases and against slow brute-force versions written here
// independently (Mann-Whitney pair counts; PRO/FPR evaluated at every threshold with an own
// 8-connected flood fill; integration segment by segment).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <set>

#include "engine/core/error.hpp"
#include "scoring/metrics/metrics.hpp"

using namespace splatpose;
using namespace splatpose::metrics;

namespace {

// ---- brute force --------------------------------------------------------------------------

double brute_auc(const std::vector<double>& s, const std::vector<int>& l) {
  double sum = 0, pairs = 0;
  for (std::size_t i = 0; i < s.size(); ++i)
    for (std::size_t j = 0; j < s.size(); ++j)
      if (l[i] == 1 && l[j] == 0) {
        pairs += 1;
        sum += s[i] > s[j] ? 1.0 : s[i] == s[j] ? 0.5 : 0.0;
      }
  return sum / pairs;
}

// Region labels by flood fill, 8 neighbours; 0 = normal, regions numbered from 1 per image.
std::vector<int> brute_regions(const std::vector<std::uint8_t>& mask, int w, int h, int& count) {
  std::vector<int> label(mask.size(), 0);
  count = 0;
  for (int start = 0; start < w * h; ++start) {
    if (mask[start] == 0 || label[start] != 0) continue;
    label[start] = ++count;
    std::vector<int> stack{start};
    while (!stack.empty()) {
      const int p = stack.back();
      stack.pop_back();
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const int x = p % w + dx, y = p / w + dy;
          if (x < 0 || y < 0 || x >= w || y >= h) continue;
          const int q = y * w + x;
          if (mask[q] != 0 && label[q] == 0) label[q] = count, stack.push_back(q);
        }
    }
  }
  return label;
}

// The whole FPR/PRO curve: (0,0), then PRO and FPR recomputed from scratch at every distinct score.
Curve brute_pro_curve(const MapSet& set) {
  std::vector<std::vector<int>> labels;
  std::vector<int> counts;
  std::set<float, std::greater<float>> thresholds;
  for (std::size_t i = 0; i < set.maps.size(); ++i) {
    int n = 0;
    labels.push_back(brute_regions(set.masks[i], set.width, set.height, n));
    counts.push_back(n);
    thresholds.insert(set.maps[i].begin(), set.maps[i].end());
  }
  Curve c{{0.0}, {0.0}};
  for (const float t : thresholds) {
    double fp = 0, normal = 0, overlap_sum = 0, regions = 0;
    for (std::size_t i = 0; i < set.maps.size(); ++i) {
      std::vector<double> hit(counts[i] + 1, 0), size(counts[i] + 1, 0);
      for (std::size_t p = 0; p < set.maps[i].size(); ++p) {
        const int r = labels[i][p];
        const bool above = set.maps[i][p] >= t;
        if (r == 0) {
          normal += 1;
          fp += above;
        } else {
          size[r] += 1;
          hit[r] += above;
        }
      }
      for (int r = 1; r <= counts[i]; ++r) overlap_sum += hit[r] / size[r], regions += 1;
    }
    c.x.push_back(fp / normal);
    c.y.push_back(overlap_sum / regions);
  }
  return c;
}

// Area of each segment clipped to [0, limit], summed (no early exit, unlike the library).
double brute_area(const Curve& c, double limit) {
  double area = 0;
  for (std::size_t i = 1; i < c.x.size(); ++i) {
    const double x0 = c.x[i - 1], y0 = c.y[i - 1], x1 = c.x[i], y1 = c.y[i];
    if (x0 >= limit) break;
    if (x1 <= limit) {
      area += 0.5 * (y0 + y1) * (x1 - x0);
    } else {
      const double yl = y0 + (y1 - y0) * (limit - x0) / (x1 - x0);
      area += 0.5 * (y0 + yl) * (limit - x0);
    }
  }
  return area;
}

MapSet one_image(int w, int h, std::vector<float> map, std::vector<std::uint8_t> mask) {
  MapSet s;
  s.width = w;
  s.height = h;
  s.maps.push_back(std::move(map));
  s.masks.push_back(std::move(mask));
  return s;
}

void expect_curve_near(const Curve& got, const Curve& want, double tol) {
  ASSERT_EQ(got.x.size(), want.x.size());
  ASSERT_EQ(got.y.size(), want.y.size());
  for (std::size_t i = 0; i < got.x.size(); ++i) {
    EXPECT_NEAR(got.x[i], want.x[i], tol) << "vertex " << i;
    EXPECT_NEAR(got.y[i], want.y[i], tol) << "vertex " << i;
  }
}

template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    return e.what();
  }
  return "(no error)";
}

// ---- image ROC -----------------------------------------------------------------------------

TEST(RocAuc, PerfectAndInverseSeparation) {
  EXPECT_DOUBLE_EQ(roc_auc({0.1, 0.2, 0.8, 0.9}, {0, 0, 1, 1}), 1.0);
  EXPECT_DOUBLE_EQ(roc_auc({0.1, 0.2, 0.8, 0.9}, {1, 1, 0, 0}), 0.0);
}

TEST(RocAuc, TiesCountHalf) {
  // pairs (pos, neg): (2,1)=1 (2,2)=1/2 (3,1)=1 (3,2)=1 -> 3.5/4; scikit-learn gives 0.875 too.
  EXPECT_DOUBLE_EQ(roc_auc({1, 2, 2, 3}, {0, 0, 1, 1}), 0.875);
  EXPECT_DOUBLE_EQ(roc_auc({0.5, 0.5, 0.5, 0.5}, {0, 1, 0, 1}), 0.5);
  EXPECT_DOUBLE_EQ(roc_auc({-0.0, 0.0}, {0, 1}), 0.5);  // -0 == +0
}

TEST(RocAuc, CurveHasOneVertexPerDistinctScore) {
  const Curve c = roc_curve({1, 2, 2, 3}, {0, 0, 1, 1});
  expect_curve_near(c, Curve{{0, 0, 0.5, 1}, {0, 0.5, 1, 1}}, 0);
  EXPECT_DOUBLE_EQ(curve_area(c, 1.0), 0.875);
}

TEST(RocAuc, DegenerateInputIsAnError) {
  EXPECT_NE(error_of([] { roc_auc({0.1, 0.7, 0.3}, {0, 0, 0}); }).find("all 3 samples are normal"),
            std::string::npos);
  EXPECT_NE(error_of([] { roc_auc({0.1, 0.7}, {1, 1}); }).find("both classes"), std::string::npos);
  EXPECT_NE(error_of([] { roc_curve({0.1, 0.7}, {0, 0}); }).find("both classes"), std::string::npos);
  EXPECT_NE(error_of([] { roc_auc({}, {}); }).find("no scores"), std::string::npos);
  EXPECT_NE(error_of([] { roc_auc({0.1, 0.2}, {0}); }).find("2 scores but 1 labels"), std::string::npos);
  EXPECT_NE(error_of([] { roc_auc({0.1, 0.2}, {0, 2}); }).find("not 0 or 1"), std::string::npos);
  EXPECT_NE(error_of([] { roc_auc({0.1, std::nan("")}, {0, 1}); }).find("NaN"), std::string::npos);
}

TEST(RocAuc, MatchesMannWhitneyOnRandomDataWithTies) {
  std::mt19937 rng(1);
  for (int trial = 0; trial < 40; ++trial) {
    const int n = 2 + trial * 5;
    const int levels = trial % 3 == 0 ? 4 : trial % 3 == 1 ? 30 : 1000000;
    std::uniform_int_distribution<int> level(0, levels - 1);
    std::bernoulli_distribution positive(trial % 4 == 0 ? 0.1 : 0.5);
    std::vector<double> s(n);
    std::vector<int> l(n);
    for (int i = 0; i < n; ++i) {
      l[i] = positive(rng);
      s[i] = level(rng) / double(levels) - 0.5 + 0.3 * l[i] * (trial % 2);
    }
    l[0] = 0, l[1] = 1;  // both classes
    const double want = brute_auc(s, l);
    EXPECT_NEAR(roc_auc(s, l), want, 1e-12) << "trial " << trial;
    const Curve c = roc_curve(s, l);
    EXPECT_NEAR(curve_area(c, 1.0), want, 1e-12) << "trial " << trial;
    EXPECT_EQ(c.x.size(), std::set<double>(s.begin(), s.end()).size() + 1);
    EXPECT_DOUBLE_EQ(c.x.back(), 1.0);
    EXPECT_DOUBLE_EQ(c.y.back(), 1.0);
  }
}

// ---- pixel AUROC ---------------------------------------------------------------------------

TEST(PixelAuroc, HandComputedWithTie) {
  // positives 0.9, 0.5; negatives 0.1, 0.5: 1 + 1 + 1 + 1/2 of 4 pairs
  const MapSet s = one_image(2, 2, {0.9f, 0.1f, 0.5f, 0.5f}, {255, 0, 1, 0});
  EXPECT_DOUBLE_EQ(pixel_auroc(s), 0.875);
}

TEST(PixelAuroc, OverAllImagesIncludingGoodOnes) {
  MapSet s = one_image(2, 1, {0.8f, 0.2f}, {1, 0});
  s.maps.push_back({0.9f, 0.1f});  // a good image whose pixel beats the defect
  s.masks.push_back({0, 0});
  // positive 0.8 against negatives 0.2, 0.9, 0.1
  EXPECT_DOUBLE_EQ(pixel_auroc(s), 2.0 / 3.0);
}

TEST(PixelAuroc, DegenerateAndMalformedSetsAreErrors) {
  const MapSet none = one_image(2, 2, {0.1f, 0.2f, 0.3f, 0.4f}, {0, 0, 0, 0});
  EXPECT_NE(error_of([&] { pixel_auroc(none); }).find("no defect pixel"), std::string::npos);
  const MapSet all = one_image(2, 1, {0.1f, 0.2f}, {1, 1});
  EXPECT_NE(error_of([&] { pixel_auroc(all); }).find("both classes"), std::string::npos);
  MapSet bad = one_image(2, 2, {0.1f, 0.2f, 0.3f}, {0, 1, 0, 0});
  EXPECT_NE(error_of([&] { pixel_auroc(bad); }).find("map 0 has 3 values, expected 2x2"), std::string::npos);
  bad = one_image(2, 2, {0.1f, 0.2f, 0.3f, 0.4f}, {0, 1, 0});
  EXPECT_NE(error_of([&] { aupro(bad); }).find("mask 0 has 3 values"), std::string::npos);
  bad = one_image(2, 2, {0.1f, 0.2f, 0.3f, 0.4f}, {0, 1, 0, 0});
  bad.masks.clear();
  EXPECT_NE(error_of([&] { pixel_auroc(bad); }).find("1 maps but 0 masks"), std::string::npos);
  bad = one_image(1, 2, {0.1f, std::numeric_limits<float>::quiet_NaN()}, {0, 1});
  EXPECT_NE(error_of([&] { pixel_auroc(bad); }).find("NaN"), std::string::npos);
  EXPECT_NE(error_of([] { pixel_auroc(MapSet{}); }).find("map size 0x0"), std::string::npos);
}

// ---- AUPRO ---------------------------------------------------------------------------------

TEST(Aupro, EightConnectedRegionsAndOnePixelRegion) {
  // 5x5: region A = (0,0) and (1,1), diagonal neighbours, so ONE region of 2 pixels under
  // 8-connectivity; region B = (4,4), one pixel. Normals: one at 0.85, 21 tied at 0.5.
  std::vector<float> map(25, 0.5f);
  std::vector<std::uint8_t> mask(25, 0);
  map[0] = 0.9f, mask[0] = 1;    // A
  map[6] = 0.1f, mask[6] = 1;    // A
  map[24] = 0.8f, mask[24] = 1;  // B
  map[2] = 0.85f;
  const MapSet s = one_image(5, 5, map, mask);
  // Vertices: t=0.9 (0, 1/4); 0.85 (1/22, 1/4); 0.8 (1/22, 3/4); 0.5 (1, 3/4); 0.1 (1, 1).
  // With 4-connectivity A would be two regions and PRO at 0.9 would be 1/3.
  const double x1 = 1.0 / 22.0;
  expect_curve_near(pro_curve(s, 1.0), Curve{{0, 0, x1, x1, 1, 1}, {0, 0.25, 0.25, 0.75, 0.75, 1}}, 1e-15);
  // Cut at 0.3 between (1/22, 3/4) and (1, 3/4): interpolated vertex (0.3, 3/4).
  expect_curve_near(pro_curve(s, 0.3), Curve{{0, 0, x1, x1, 0.3}, {0, 0.25, 0.25, 0.75, 0.75}}, 1e-15);
  EXPECT_NEAR(aupro(s), (0.25 * x1 + 0.75 * (0.3 - x1)) / 0.3, 1e-14);
  EXPECT_NEAR(aupro(s, 1.0), 0.25 * x1 + 0.75 * (1 - x1), 1e-14);
}

TEST(Aupro, LimitExactlyOnAVertexAddsNoInterpolation) {
  // 12x1: defects at 0 (score 1.0) and 11 (score 0.75), two one-pixel regions; ten normals.
  // The third normal (0.8) puts FPR at exactly 3/10 = 0.3, then the second region joins at
  // the same FPR: both vertices at x = 0.3 count (the reference keeps x <= limit).
  const MapSet s = one_image(12, 1, {1.0f, 0.9f, 0.85f, 0.8f, 0.7f, 0.6f, 0.5f, 0.4f, 0.3f, 0.2f, 0.1f, 0.75f},
                             {1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1});
  expect_curve_near(pro_curve(s, 0.3), Curve{{0, 0, 0.1, 0.2, 0.3, 0.3}, {0, 0.5, 0.5, 0.5, 0.5, 1}}, 0);
  EXPECT_NEAR(aupro(s, 0.3), 0.5, 1e-15);
  // Limit between vertices on a flat stretch.
  EXPECT_NEAR(aupro(s, 0.25), 0.5, 1e-15);
  // Limit 0.35 between (0.3, 1) and (0.4, 1): 0.15 + 0.05 over 0.35.
  EXPECT_NEAR(aupro(s, 0.35), (0.15 + 0.05) / 0.35, 1e-15);
}

TEST(Aupro, LimitBetweenVerticesInterpolatesATiedVertex) {
  // Defect 0.9, normal 0.5, defect 0.5 (tied with the normal: one vertex), normal 0.1.
  // Vertices (0, 1/2), (1/2, 1), (1, 1); at 0.3 the PRO is 1/2 + 1/2 * 0.3/0.5 = 0.8.
  const MapSet s = one_image(4, 1, {0.9f, 0.5f, 0.5f, 0.1f}, {1, 0, 1, 0});
  EXPECT_NEAR(aupro(s), 0.5 * (0.5 + 0.8) * 0.3 / 0.3, 1e-15);
  EXPECT_NEAR(aupro(s, 1.0), 0.5 * (0.5 + 1.0) * 0.5 + 0.5, 1e-15);
  const Curve c = pro_curve(s);
  ASSERT_EQ(c.x.size(), 3u);
  EXPECT_DOUBLE_EQ(c.x[2], 0.3);
  EXPECT_NEAR(c.y[2], 0.8, 1e-15);
}

TEST(Aupro, IsOneForAPerfectMapAndZeroForItsInverse) {
  // Every defect pixel above every normal pixel: PRO reaches 1 at FPR 0 -> AUPRO 1.
  MapSet s = one_image(3, 3, {0.9f, 0.8f, 0.1f, 0.2f, 0.3f, 0.1f, 0.2f, 0.3f, 0.95f}, {1, 1, 0, 0, 0, 0, 0, 0, 1});
  EXPECT_DOUBLE_EQ(aupro(s), 1.0);
  EXPECT_DOUBLE_EQ(pixel_auroc(s), 1.0);
  for (auto& v : s.maps[0]) v = -v;  // inverse: PRO stays 0 until FPR 1
  EXPECT_DOUBLE_EQ(aupro(s), 0.0);
  EXPECT_DOUBLE_EQ(pixel_auroc(s), 0.0);
}

TEST(Aupro, DegenerateInputIsAnError) {
  const MapSet none = one_image(2, 2, {0.1f, 0.2f, 0.3f, 0.4f}, {0, 0, 0, 0});
  EXPECT_NE(error_of([&] { aupro(none); }).find("no defect region"), std::string::npos);
  EXPECT_NE(error_of([&] { pixel_metrics(none); }).find("no defect pixel"), std::string::npos);
  const MapSet all = one_image(2, 1, {0.1f, 0.2f}, {1, 1});
  EXPECT_NE(error_of([&] { aupro(all); }).find("every pixel is a defect"), std::string::npos);
  const MapSet ok = one_image(2, 1, {0.1f, 0.2f}, {0, 1});
  EXPECT_NE(error_of([&] { aupro(ok, 0.0); }).find("not in (0, 1]"), std::string::npos);
  EXPECT_NE(error_of([&] { pro_curve(ok, 1.5); }).find("not in (0, 1]"), std::string::npos);
}

// Random sets: region shapes from sparse random pixels (many one-pixel and diagonal regions),
// some all-good images, scores on a few levels (ties across classes) or continuous.
MapSet random_set(std::mt19937& rng, int images, int w, int h, int levels, double defect_p, bool signed_scores) {
  MapSet s;
  s.width = w, s.height = h;
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  std::uniform_int_distribution<int> level(0, std::max(levels, 1) - 1), mask_value(1, 255);
  std::bernoulli_distribution defect(defect_p);
  for (int i = 0; i < images; ++i) {
    std::vector<float> map(w * h);
    std::vector<std::uint8_t> mask(w * h, 0);
    const bool good = i % 3 == 2;
    for (int p = 0; p < w * h; ++p) {
      if (!good && defect(rng)) mask[p] = std::uint8_t(mask_value(rng));
      float v = levels > 0 ? float(level(rng)) / float(levels) : u(rng);
      if (mask[p] && u(rng) < 0.6f) v += 0.2f;  // informative, not perfect
      if (levels > 0) v = std::round(v * levels) / float(levels);
      map[p] = signed_scores ? v - 0.5f : v;
    }
    s.maps.push_back(std::move(map));
    s.masks.push_back(std::move(mask));
  }
  return s;
}

TEST(PixelMetrics, MatchBruteForceOnRandomSets) {
  std::mt19937 rng(42);
  struct Config {
    int images, w, h, levels;
    double defect_p;
    bool signed_scores;
  };
  const Config configs[] = {{4, 9, 7, 5, 0.15, false},   {5, 12, 10, 8, 0.08, true},  {3, 16, 16, 0, 0.1, false},
                            {6, 8, 8, 3, 0.4, false},     {2, 20, 5, 40, 0.05, true},  {7, 6, 11, 0, 0.25, true},
                            {3, 13, 13, 12, 0.2, false},  {1, 30, 30, 0, 0.02, false}};
  for (std::size_t ci = 0; ci < std::size(configs); ++ci) {
    const Config& cf = configs[ci];
    const MapSet s = random_set(rng, cf.images, cf.w, cf.h, cf.levels, cf.defect_p, cf.signed_scores);
    std::vector<double> scores;
    std::vector<int> labels;
    for (std::size_t i = 0; i < s.maps.size(); ++i)
      for (std::size_t p = 0; p < s.maps[i].size(); ++p)
        scores.push_back(s.maps[i][p]), labels.push_back(s.masks[i][p] > 0);
    const double auc = brute_auc(scores, labels);
    EXPECT_NEAR(pixel_auroc(s), auc, 1e-12) << "config " << ci;
    EXPECT_NEAR(roc_auc(scores, labels), auc, 1e-12) << "config " << ci;

    const Curve full = brute_pro_curve(s);
    const double on_vertex = *std::find_if(full.x.begin(), full.x.end(), [](double x) { return x > 0.2; });
    for (const double limit : {0.3, 1.0, 0.05, 0.173, on_vertex}) {
      EXPECT_NEAR(aupro(s, limit), brute_area(full, limit) / limit, 1e-12) << "config " << ci << " limit " << limit;
      // The cut curve: the brute vertices up to the limit, then the interpolated one.
      Curve want;
      for (std::size_t i = 0; i < full.x.size() && full.x[i] <= limit; ++i)
        want.x.push_back(full.x[i]), want.y.push_back(full.y[i]);
      if (want.x.back() < limit) {
        const std::size_t i = want.x.size();
        want.x.push_back(limit);
        want.y.push_back(full.y[i - 1] + (full.y[i] - full.y[i - 1]) * (limit - full.x[i - 1]) / (full.x[i] - full.x[i - 1]));
      }
      expect_curve_near(pro_curve(s, limit), want, 1e-12);
    }
    const PixelMetrics m = pixel_metrics(s);
    EXPECT_NEAR(m.pixel_auroc, auc, 1e-12);
    EXPECT_NEAR(m.aupro, brute_area(full, 0.3) / 0.3, 1e-12);
    EXPECT_EQ(m.pro.x.size(), pro_curve(s).x.size());
    EXPECT_EQ(m.normal_pixels + m.defect_pixels, std::int64_t(s.maps.size()) * s.width * s.height);
    int regions = 0;
    for (const auto& mask : s.masks) {
      int n = 0;
      brute_regions(mask, s.width, s.height, n);
      regions += n;
    }
    EXPECT_EQ(m.regions, regions);
  }
}

TEST(PixelMetrics, RadixSortedPixelsAgreeWithComparisonSortedScores) {
  // 20 x 64x64 continuous scores (every radix pass runs) against roc_auc's std::sort path.
  std::mt19937 rng(3);
  const MapSet s = random_set(rng, 20, 64, 64, 0, 0.05, true);
  std::vector<double> scores;
  std::vector<int> labels;
  for (std::size_t i = 0; i < s.maps.size(); ++i)
    for (std::size_t p = 0; p < s.maps[i].size(); ++p)
      scores.push_back(s.maps[i][p]), labels.push_back(s.masks[i][p] > 0);
  const double auc = pixel_auroc(s);
  EXPECT_NEAR(auc, roc_auc(scores, labels), 1e-12);
  EXPECT_GT(auc, 0.6);  // the defects were raised: not a trivially constant answer
  EXPECT_LT(auc, 0.99);
}

TEST(PixelMetrics, SignedZerosAndInfinitiesOrderLikeFloats) {
  const float inf = std::numeric_limits<float>::infinity();
  const MapSet s = one_image(6, 1, {-0.0f, 0.0f, inf, -inf, -1.0f, 1e-30f}, {1, 0, 1, 0, 0, 1});
  std::vector<double> scores(s.maps[0].begin(), s.maps[0].end());
  std::vector<int> labels(s.masks[0].begin(), s.masks[0].end());
  EXPECT_NEAR(pixel_auroc(s), brute_auc(scores, labels), 1e-15);
  EXPECT_NEAR(aupro(s, 1.0), brute_area(brute_pro_curve(s), 1.0), 1e-15);
}

// ---- helpers -------------------------------------------------------------------------------

TEST(CurveArea, InterpolatesAtTheLimitAndRejectsDecreasingX) {
  const Curve c{{0, 0.2, 0.6, 1.0}, {0, 0.4, 0.8, 1.0}};
  EXPECT_NEAR(curve_area(c, 0.2), 0.04, 1e-15);
  EXPECT_NEAR(curve_area(c, 0.4), 0.04 + 0.5 * (0.4 + 0.6) * 0.2, 1e-15);
  EXPECT_NEAR(curve_area(c, 1.0), 0.04 + 0.24 + 0.36, 1e-15);
  EXPECT_NE(error_of([] { curve_area(Curve{{0, 0.5, 0.4}, {0, 1, 1}}); }).find("x decreases at vertex 2"),
            std::string::npos);
  EXPECT_NE(error_of([] { curve_area(Curve{{0, 1}, {0}}); }).find("2 x values but 1 y"), std::string::npos);
}

TEST(NormalizeMinMax, OverAllMapsAtOnce) {
  std::vector<std::vector<float>> maps{{1.0f, 3.0f}, {5.0f}, {}};
  const auto [lo, hi] = normalize_min_max(maps);
  EXPECT_EQ(lo, 1.0f);
  EXPECT_EQ(hi, 5.0f);
  EXPECT_EQ(maps[0], (std::vector<float>{0.0f, 0.5f}));
  EXPECT_EQ(maps[1], (std::vector<float>{1.0f}));

  std::vector<std::vector<float>> flat{{2.0f, 2.0f}};
  EXPECT_EQ(normalize_min_max(flat), (std::pair<float, float>{2.0f, 2.0f}));
  EXPECT_EQ(flat[0], (std::vector<float>{0.0f, 0.0f}));

  std::vector<std::vector<float>> nan{{1.0f, std::numeric_limits<float>::quiet_NaN()}};
  EXPECT_NE(error_of([&] { normalize_min_max(nan); }).find("NaN"), std::string::npos);
  std::vector<std::vector<float>> empty{{}};
  EXPECT_NE(error_of([&] { normalize_min_max(empty); }).find("no values"), std::string::npos);
  std::vector<std::vector<float>> huge{{-3e38f, 0.0f, 3e38f}};
  normalize_min_max(huge);
  EXPECT_EQ(huge[0], (std::vector<float>{0.0f, 0.5f, 1.0f}));
}

}  // namespace

// Counted by hand: scores 0.1 0.4 0.5 0.5 0.9 with labels 0 1 0 1 1 at threshold 0.5
// (>= is anomalous): predicted 0 0 1 1 1 -> tp 2 (0.5, 0.9), fp 1 (0.5), tn 1, fn 1 (0.4).
TEST(Metrics, ConfusionAtAThresholdCountsTiesAsAnomalous) {
  const Confusion c = confusion_at({0.1, 0.4, 0.5, 0.5, 0.9}, {0, 1, 0, 1, 1}, 0.5);
  EXPECT_EQ(c.tp, 2);
  EXPECT_EQ(c.fp, 1);
  EXPECT_EQ(c.tn, 1);
  EXPECT_EQ(c.fn, 1);
  EXPECT_DOUBLE_EQ(c.precision(), 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(c.recall(), 2.0 / 3.0);
  EXPECT_DOUBLE_EQ(c.f1(), 4.0 / 6.0);
  // Nothing predicted anomalous: precision undefined, recall 0, F1 0.
  const Confusion none = confusion_at({0.1, 0.2}, {0, 1}, 0.5);
  EXPECT_TRUE(std::isnan(none.precision()));
  EXPECT_DOUBLE_EQ(none.recall(), 0.0);
  EXPECT_DOUBLE_EQ(none.f1(), 0.0);
  // Only good images, all predicted good: every rate undefined.
  EXPECT_TRUE(std::isnan(confusion_at({0.1}, {0}, 0.5).f1()));
  EXPECT_THROW(confusion_at({0.1}, {0, 1}, 0.5), Error);
  EXPECT_THROW(confusion_at({0.1}, {2}, 0.5), Error);
  EXPECT_THROW(confusion_at({std::nan("")}, {0}, 0.5), Error);
}
