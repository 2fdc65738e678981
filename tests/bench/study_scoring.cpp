// Which terms of the anomaly map separate the defects from the render's own error?
// study_scoring --object OBJ --eval EVAL_OUT [--weights FILE]
//
// Reads the pseudo-references an `eval` run wrote (EVAL_OUT/renders/<name>.png, at the
// model's size), recomputes for every query the map's five terms (ImageNet-normalised RGB
// and the four taps, each upsampled to 224, unblurred), and prints image AUROC, pixel
// AUROC and AUPRO for variants of the map: the reference sum, each term alone, each term
// left out, and terms scaled to an equal mean over all test maps (label-free). A study,
// not a test: the renders are 8-bit PNGs, so the reference row only approximates eval's.
#include <algorithm>
#include <array>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <numeric>
#include <sstream>
#include <string>
#include <vector>

#include "engine/core/error.hpp"
#include "engine/dataset/image.hpp"
#include "engine/dataset/madsim.hpp"
#include "engine/vk/context.hpp"
#include "scoring/metrics/metrics.hpp"
#include "cli/pipeline/evaluate.hpp"
#include "scoring/anomaly_map.hpp"
#include "scoring/cnn/reference_cnn.hpp"
#include "scoring/scorer.hpp"

using namespace splatpose;
namespace fs = std::filesystem;

namespace {

constexpr int kSize = pipeline::kMapSize;
constexpr int kTerms = 5;  // RGB, tap0 .. tap3
const char* const kTermNames[kTerms] = {"rgb", "tap0 (s2)", "tap1 (s4)", "tap2 (s8)", "tap3 (s16)"};

struct Query {
  std::string name, type;
  std::array<std::vector<float>, kTerms> terms;  // 224 x 224 each
  std::vector<std::uint8_t> mask;
};

// How a query's map becomes its image score. The reference takes the maximum; the others
// discount what the whole image shares (a render that is off everywhere), computed on the
// raw blurred map, before the object-wide min-max normalisation.
enum class Pooling { kMax, kMaxMinusMean, kMaxOverMean, kMaxMinusP90, kTop64Mean, kMaxOfHighPass };
const char* pooling_name(Pooling p) {
  switch (p) {
    case Pooling::kMax: return "max";
    case Pooling::kMaxMinusMean: return "max - mean";
    case Pooling::kMaxOverMean: return "max / mean";
    case Pooling::kMaxMinusP90: return "max - p90";
    case Pooling::kTop64Mean: return "mean of top 64 px";
    case Pooling::kMaxOfHighPass: return "max of map - blur32(map)";
  }
  return "?";
}

struct Variant {
  std::string name;
  std::array<double, kTerms> weight;
  float sigma = scoring::kBlurSigma;
  int taps = scoring::kBlurTaps;
  Pooling pooling = Pooling::kMax;
};

double image_score(const std::vector<float>& map, Pooling p) {
  const double max = *std::max_element(map.begin(), map.end());
  const double mean = std::accumulate(map.begin(), map.end(), 0.0) / map.size();
  std::vector<float> sorted;
  if (p == Pooling::kMaxMinusP90 || p == Pooling::kTop64Mean) sorted = map;
  switch (p) {
    case Pooling::kMax: return max;
    case Pooling::kMaxMinusMean: return max - mean;
    case Pooling::kMaxOverMean: return max / std::max(mean, 1e-12);
    case Pooling::kMaxMinusP90: {
      std::nth_element(sorted.begin(), sorted.begin() + sorted.size() * 9 / 10, sorted.end());
      return max - sorted[sorted.size() * 9 / 10];
    }
    case Pooling::kTop64Mean: {
      std::partial_sort(sorted.begin(), sorted.begin() + 64, sorted.end(), std::greater<float>());
      return std::accumulate(sorted.begin(), sorted.begin() + 64, 0.0) / 64;
    }
    case Pooling::kMaxOfHighPass: {
      const std::vector<float> low = scoring::gaussian_blur(map, kSize, kSize, 129, 32.0f);
      double m = -1e30;
      for (std::size_t i = 0; i < map.size(); ++i) m = std::max(m, double(map[i]) - low[i]);
      return m;
    }
  }
  return max;
}

void evaluate(const std::vector<Query>& queries, const Variant& v) {
  metrics::MapSet set;
  set.width = set.height = kSize;
  std::vector<double> scores;
  std::vector<int> labels;
  for (const Query& q : queries) {
    std::vector<float> sum(std::size_t(kSize) * kSize, 0.0f);
    for (int t = 0; t < kTerms; ++t)
      if (v.weight[t] != 0)
        for (std::size_t p = 0; p < sum.size(); ++p) sum[p] += float(v.weight[t]) * q.terms[t][p];
    set.maps.push_back(scoring::gaussian_blur(sum, kSize, kSize, v.taps, v.sigma));
    set.masks.push_back(q.mask);
    labels.push_back(q.type == "good" ? 0 : 1);
    scores.push_back(image_score(set.maps.back(), v.pooling));
  }
  metrics::normalize_min_max(set.maps);
  const double image = metrics::roc_auc(scores, labels);
  const metrics::PixelMetrics px = metrics::pixel_metrics(set);
  // Per type, image AUROC against the good queries.
  std::string per_type;
  for (const char* type : {"Burrs", "Missing", "Stains"}) {
    std::vector<double> s;
    std::vector<int> l;
    for (std::size_t i = 0; i < queries.size(); ++i)
      if (queries[i].type == "good" || queries[i].type == type) {
        s.push_back(scores[i]);
        l.push_back(labels[i]);
      }
    char buf[64];
    std::snprintf(buf, sizeof buf, " %s %.3f", type, metrics::roc_auc(s, l));
    per_type += buf;
  }
  std::printf("%-34s image %.4f  pixel %.4f  AUPRO %.4f |%s\n", v.name.c_str(), image, px.pixel_auroc, px.aupro,
              per_type.c_str());
  std::fflush(stdout);
}

}  // namespace

int main(int argc, char** argv) {
  try {
    fs::path object_dir, eval_dir, weights;
    for (int i = 1; i + 1 < argc; i += 2) {
      const std::string a = argv[i];
      if (a == "--object") object_dir = argv[i + 1];
      else if (a == "--eval") eval_dir = argv[i + 1];
      else if (a == "--weights") weights = argv[i + 1];
      else throw Error("unknown option " + a);
    }
    if (object_dir.empty() || eval_dir.empty()) throw Error("usage: study_scoring --object OBJ --eval EVAL_OUT");
    const MadSimObject object = open_madsim(object_dir);
    gpu::Context ctx;
    scoring::Scorer scorer(ctx, scoring::ScorerOptions{weights});
    const scoring::InputSpec rgb_spec = scoring::imagenet_input(kSize);

    std::vector<Query> queries;
    for (const QueryImage& qi : object.queries) {
      fs::path render_path = eval_dir / "renders" / qi.name;
      if (!fs::exists(render_path)) throw Error(render_path.string() + ": no render (run eval first)");
      const Image render = to_rgb_over(read_image(render_path));
      const Image query = resize_image(load_rgb(object, qi.image_path), render.width, render.height);
      const scoring::DeviceFeatures fq = scorer.features(query), fr = scorer.features(render);
      Query q{qi.name, qi.type, {}, pipeline::mask_224(qi)};
      q.terms[0] = scoring::squared_difference(scoring::prepare_input(query, rgb_spec), scoring::prepare_input(render, rgb_spec));
      for (int t = 0; t < 4; ++t) {
        const scoring::Tensor& a = fq.taps[t];
        q.terms[t + 1] = scoring::resize_bilinear(scoring::squared_difference(a, fr.taps[t]), a.height, a.width, kSize, kSize);
      }
      queries.push_back(std::move(q));
    }
    std::printf("%zu queries of %s, renders from %s\n", queries.size(), object_dir.c_str(), eval_dir.c_str());

    // Each term's mean over every test map, and its share of the reference sum.
    std::array<double, kTerms> mean{};
    for (const Query& q : queries)
      for (int t = 0; t < kTerms; ++t)
        mean[t] += std::accumulate(q.terms[t].begin(), q.terms[t].end(), 0.0) / q.terms[t].size() / queries.size();
    const double total = std::accumulate(mean.begin(), mean.end(), 0.0);
    for (int t = 0; t < kTerms; ++t) std::printf("  %-11s mean %.4g (%.1f %% of the sum)\n", kTermNames[t], mean[t], 100 * mean[t] / total);

    std::vector<Variant> variants{{"reference (all weights 1)", {1, 1, 1, 1, 1}}};
    for (int t = 0; t < kTerms; ++t) {
      Variant v{std::string(kTermNames[t]) + " alone", {0, 0, 0, 0, 0}};
      v.weight[t] = 1;
      variants.push_back(v);
    }
    for (int t = 0; t < kTerms; ++t) {
      Variant v{std::string("without ") + kTermNames[t], {1, 1, 1, 1, 1}};
      v.weight[t] = 0;
      variants.push_back(v);
    }
    Variant equal{"equal means", {}};
    for (int t = 0; t < kTerms; ++t) equal.weight[t] = 1.0 / mean[t];
    variants.push_back(equal);
    for (float sigma : {2.0f, 8.0f}) {
      Variant v{"reference, blur sigma " + std::to_string(int(sigma)) + " (" + std::to_string(4 * int(sigma) + 1) + " taps)",
                {1, 1, 1, 1, 1}, sigma, 4 * int(sigma) + 1};
      variants.push_back(v);
    }
    for (Pooling p : {Pooling::kMaxMinusMean, Pooling::kMaxOverMean, Pooling::kMaxMinusP90, Pooling::kTop64Mean,
                      Pooling::kMaxOfHighPass}) {
      Variant v{std::string("reference, image score ") + pooling_name(p), {1, 1, 1, 1, 1}};
      v.pooling = p;
      variants.push_back(v);
    }
    for (const Variant& v : variants) evaluate(queries, v);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "study_scoring: %s\n", e.what());
    return 1;
  }
}
