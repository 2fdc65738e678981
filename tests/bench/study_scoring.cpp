// Which terms of the anomaly map separate the defects from the render's own error?
// study_scoring --object OBJ --eval EVAL_OUT [--weights FILE] [--inputs | --terms |
//               --model MODEL [--memory | --whiten | --whiten-colour | --colour-metric]]
//
// Reads the pseudo-references an `eval` run wrote (EVAL_OUT/renders/<name>.png, at the
// model's size), recomputes for every query the five terms of SplatPose's map (the
// "reference" rows: ImageNet-normalised RGB and the four taps, each upsampled to 224,
// unblurred; no colour term), and prints image AUROC, pixel AUROC and AUPRO for variants:
// the reference sum, each term alone, each term left out, and terms scaled to an equal
// mean over all test maps (label-free). A study, not a test: the renders are 8-bit PNGs,
// so the reference row only approximates eval's.
//
// --inputs also compares ways of building the terms themselves: the query low-passed
// (Gaussian, sigma in pixels of the model's size) before the CNN, so detail the model
// cannot reproduce is not scored, and each term's squared difference taken as the minimum
// over small shifts of the render (tolerance to misregistration; radius in positions of
// that term's own grid).
//
// --terms adds candidate terms (the squared CIELAB difference of the blurred 224 px images
// at three blurs, each tap's cosine distance) alone, summed, and added to the reference
// terms, at weights relative to the reference map's mean and at fixed weights, and the
// default map with narrower final blurs (of the Lab term alone, or of the whole map).
//
// --whiten (with --model) weighs each channel of every term's difference, the colour
// term's Lab difference included, by the model's own error in that channel at good views
// (held-out or training views at their known poses): per-channel variance, or the full
// covariance (Mahalanobis), before summing. It first prints the colour metric `train`
// records for the model (--colour-metric: only that); --whiten-colour stops after the
// colour rows.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <Eigen/Core>
#include <numeric>
#include <optional>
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
#include "expected_error.hpp"
#include "engine/dataset/colour.hpp"
#include "scoring/scorer.hpp"
#include "cli/pipeline/model_dir.hpp"
#include "cli/pipeline/detector.hpp"
#include "engine/splat/ply.hpp"
#include "engine/render/renderer.hpp"

using namespace splatpose;
namespace fs = std::filesystem;

namespace {

constexpr int kSize = pipeline::kMapSize;
constexpr int kTerms = 12;  // RGB, tap0 .. tap3; --terms: Lab, chroma, cosine tap0 .. tap3, mean-abs Lab
const char* const kTermNames[kTerms] = {"rgb",      "tap0 (s2)", "tap1 (s4)", "tap2 (s8)", "tap3 (s16)", "lab",
                                        "lab shift1",   "cos tap0",  "cos tap1",  "cos tap2",  "cos tap3",   "lab shift2"};

struct Query {
  std::string name, type;
  std::array<std::vector<float>, kTerms> terms;  // 224 x 224 each
  std::vector<std::uint8_t> mask;
  std::vector<float> expected;  // 224 x 224 expected map value at the query's pose (--model)
  std::vector<float> memory;    // 224 x 224 nearest-normal distance (--memory), unblurred
};

// How the terms are built from a query and its render.
struct Inputs {
  std::string name;
  float query_sigma = 0.0f;         // Gaussian low-pass of the query at the model's size, pixels
  std::array<int, kTerms> shift{};  // min-over-shift radius per term, in that term's positions
};

Image blur_image(const Image& img, float sigma) {
  if (sigma <= 0.0f) return img;
  const int taps = 2 * int(std::ceil(3.0f * sigma)) + 1;
  Image out = img;
  std::vector<float> plane(std::size_t(img.width) * img.height);
  for (int c = 0; c < img.channels; ++c) {
    for (std::size_t p = 0; p < plane.size(); ++p) plane[p] = img.pixels[p * img.channels + c];
    const auto b = scoring::gaussian_blur(plane, img.height, img.width, taps, sigma);
    for (std::size_t p = 0; p < plane.size(); ++p) out.pixels[p * img.channels + c] = b[p];
  }
  return out;
}

// An image at 224 px (antialiased resize) as a 3 x 224 x 224 RGB tensor in [0, 1].
scoring::Tensor rgb_tensor_224(const Image& img) {
  const Image r = resize_image(img, kSize, kSize);
  scoring::Tensor t(3, kSize, kSize);
  for (std::size_t p = 0; p < t.plane_size(); ++p)
    for (int c = 0; c < 3; ++c) t.plane(c)[p] = r.pixels[3 * p + c];
  return t;
}

// Both images at 224 px, blurred by sigma px, as a 3 x 224 x 224 CIELAB tensor.
scoring::Tensor lab_tensor(const Image& img, float sigma) {
  const Image b = blur_image(resize_image(img, kSize, kSize), sigma);
  scoring::Tensor t(3, kSize, kSize);
  for (std::size_t p = 0; p < t.plane_size(); ++p) {
    const Lab l = srgb_to_lab(b.pixels[3 * p], b.pixels[3 * p + 1], b.pixels[3 * p + 2]);
    t.plane(0)[p] = float(l.L), t.plane(1)[p] = float(l.a), t.plane(2)[p] = float(l.b);
  }
  return t;
}

// 1 - cos(q, r) of the feature vectors at each position (channel-normalised features).
std::vector<float> cosine_distance(const scoring::Tensor& q, const scoring::Tensor& r) {
  std::vector<float> out(q.plane_size());
  for (std::size_t p = 0; p < out.size(); ++p) {
    double qq = 0, rr = 0, qr = 0;
    for (int c = 0; c < q.channels; ++c) {
      const double a = q.plane(c)[p], b = r.plane(c)[p];
      qq += a * a;
      rr += b * b;
      qr += a * b;
    }
    out[p] = float(1.0 - qr / std::sqrt(std::max(qq * rr, 1e-20)));
  }
  return out;
}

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

// How the blurred map is standardised by the model's expected error X at that pose
// (scoring/expected_error.hpp): none, map / (X + tau), or map - kappa X.
enum class Standardise { kNone, kDivide, kSubtract, kMinusP90, kMemorySum, kMemoryProduct, kMemoryMin, kMemoryAlone };

struct Variant {
  std::string name;
  std::array<double, kTerms> weight;
  float sigma = scoring::kBlurSigma;
  int taps = scoring::kBlurTaps;
  Pooling pooling = Pooling::kMax;
  Standardise standardise = Standardise::kNone;
  double param = 0;  // tau or kappa
  // > 0: the Lab term (5) takes its own final blur of this sigma (4 sigma + 1 taps)
  // instead of the map's, so that a defect of a few pixels keeps its peak.
  float colour_final_sigma = 0;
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
    std::vector<float> sum(std::size_t(kSize) * kSize, 0.0f), colour(sum.size(), 0.0f);
    for (int t = 0; t < kTerms; ++t)
      if (v.weight[t] != 0) {
        std::vector<float>& into = t == 5 && v.colour_final_sigma > 0 ? colour : sum;
        for (std::size_t p = 0; p < sum.size(); ++p) into[p] += float(v.weight[t]) * q.terms[t][p];
      }
    set.maps.push_back(scoring::gaussian_blur(sum, kSize, kSize, v.taps, v.sigma));
    if (v.colour_final_sigma > 0) {
      const int taps = 2 * int(std::ceil(2 * v.colour_final_sigma)) + 1;
      const std::vector<float> c = scoring::gaussian_blur(colour, kSize, kSize, taps, v.colour_final_sigma);
      for (std::size_t p = 0; p < c.size(); ++p) set.maps.back()[p] += c[p];
    }
    if (v.standardise >= Standardise::kMemorySum) {
      std::vector<float>& m = set.maps.back();
      const std::vector<float> mem = scoring::gaussian_blur(q.memory, kSize, kSize, v.taps, v.sigma);
      for (std::size_t p = 0; p < m.size(); ++p) {
        const double k = v.param * mem[p];
        switch (v.standardise) {
          case Standardise::kMemorySum: m[p] = float(m[p] + k); break;
          case Standardise::kMemoryProduct: m[p] = float(std::sqrt(std::max(0.0, double(m[p]) * k))); break;
          case Standardise::kMemoryMin: m[p] = float(std::min(double(m[p]), k)); break;
          default: m[p] = float(k); break;
        }
      }
    } else if (v.standardise == Standardise::kMinusP90) {
      // The whole map less its own 90th percentile: score (max) and pixels stay comparable
      // with one threshold.
      std::vector<float>& m = set.maps.back();
      std::vector<float> sorted = m;
      std::nth_element(sorted.begin(), sorted.begin() + sorted.size() * 9 / 10, sorted.end());
      const float p90 = sorted[sorted.size() * 9 / 10];
      for (float& x : m) x -= p90;
    } else if (v.standardise != Standardise::kNone) {
      std::vector<float>& m = set.maps.back();
      for (std::size_t p = 0; p < m.size(); ++p)
        m[p] = v.standardise == Standardise::kDivide ? float(m[p] / (q.expected[p] + v.param))
                                                     : float(m[p] - v.param * q.expected[p]);
    }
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

// A query (at the render's size) and its pseudo-reference from eval.
struct Pair {
  std::string name, type;
  Image query, render;
  scoring::DeviceFeatures render_features;
  std::vector<std::uint8_t> mask;
};

// Squared distance of every column of `q` (C x P) to its nearest column of `bank` (C x M).
std::vector<float> nearest_distance(const Eigen::MatrixXf& q, const Eigen::MatrixXf& bank,
                                    const Eigen::VectorXf& bank_norms) {
  std::vector<float> out(q.cols(), std::numeric_limits<float>::max());
  constexpr int kBlock = 4096;
  for (Eigen::Index b = 0; b < bank.cols(); b += kBlock) {
    const Eigen::Index n = std::min<Eigen::Index>(kBlock, bank.cols() - b);
    const Eigen::MatrixXf dots = bank.middleCols(b, n).transpose() * q;  // n x P
    for (Eigen::Index p = 0; p < q.cols(); ++p) {
      const float qn = q.col(p).squaredNorm();
      float best = out[p];
      for (Eigen::Index j = 0; j < n; ++j) best = std::min(best, qn + bank_norms[b + j] - 2 * dots(j, p));
      out[p] = std::max(best, 0.0f);
    }
  }
  return out;
}

Eigen::MatrixXf columns(const scoring::Tensor& t) {
  Eigen::MatrixXf m(t.channels, Eigen::Index(t.plane_size()));
  for (int c = 0; c < t.channels; ++c)
    for (std::size_t p = 0; p < t.plane_size(); ++p) m(c, Eigen::Index(p)) = t.plane(c)[p];
  return m;
}

// PatchCore-style memory of normal appearance: every tap feature of the reference views
// the model was trained on (every `stride`-th position), and each query position's
// distance to its nearest normal feature, upsampled and summed over the taps like the map.
void memory_study(scoring::Scorer& scorer, const MadSimObject& object, const fs::path& model_dir,
                  const std::vector<Pair>& pairs, std::vector<Query>& queries) {
  const pipeline::ModelInfo info = pipeline::read_model_info(model_dir);
  const MadSimObject at_model = at_load_size(object, std::max(info.camera.width, info.camera.height));
  std::map<std::string, const ReferenceView*> by_name;
  for (const ReferenceView& r : at_model.references) by_name[r.name] = &r;
  std::array<std::vector<Eigen::VectorXf>, 4> cols;
  for (std::size_t i = 0; i < info.sfm_references.size(); ++i) {
    const scoring::DeviceFeatures f = scorer.features(load_rgb(at_model, by_name.at(info.sfm_references[i])->image_path));
    for (int t = 0; t < 4; ++t) {
      const Eigen::MatrixXf m = columns(f.taps[t]);
      // Finer taps have more positions: keep about the same number from each tap.
      const Eigen::Index step = std::max<Eigen::Index>(1, m.cols() / 196);
      for (Eigen::Index p = Eigen::Index(i) % step; p < m.cols(); p += step) cols[t].push_back(m.col(p));
    }
  }
  std::array<Eigen::MatrixXf, 4> bank;
  std::array<Eigen::VectorXf, 4> norms;
  for (int t = 0; t < 4; ++t) {
    bank[t].resize(cols[t].front().size(), Eigen::Index(cols[t].size()));
    for (std::size_t j = 0; j < cols[t].size(); ++j) bank[t].col(Eigen::Index(j)) = cols[t][j];
    norms[t] = bank[t].colwise().squaredNorm().transpose();
    std::printf("memory bank tap %d: %ld features of %ld channels\n", t, long(bank[t].cols()), long(bank[t].rows()));
  }
  std::array<double, 4> tap_mean{};
  std::vector<std::array<std::vector<float>, 4>> per_tap(queries.size());
  for (std::size_t i = 0; i < queries.size(); ++i) {
    const scoring::DeviceFeatures fq = scorer.features(pairs[i].query);
    for (int t = 0; t < 4; ++t) {
      const scoring::Tensor& a = fq.taps[t];
      per_tap[i][t] = scoring::resize_bilinear(nearest_distance(columns(a), bank[t], norms[t]), a.height, a.width,
                                               kSize, kSize);
      tap_mean[t] += std::accumulate(per_tap[i][t].begin(), per_tap[i][t].end(), 0.0) / per_tap[i][t].size();
    }
  }
  for (int t = 0; t < 4; ++t) std::printf("  memory tap %d mean %.4g\n", t, tap_mean[t] / queries.size());
  double map_mean = 0, mem_mean = 0;
  for (std::size_t i = 0; i < queries.size(); ++i) {
    Query& q = queries[i];
    q.memory.assign(std::size_t(kSize) * kSize, 0.0f);
    for (int t = 0; t < 4; ++t)
      for (std::size_t p = 0; p < q.memory.size(); ++p) q.memory[p] += per_tap[i][t][p];
    mem_mean += std::accumulate(q.memory.begin(), q.memory.end(), 0.0) / q.memory.size() / queries.size();
    for (int t = 0; t < kTerms; ++t)
      map_mean += std::accumulate(q.terms[t].begin(), q.terms[t].end(), 0.0) / q.terms[t].size() / queries.size();
  }
  std::printf("mean map %.4g, mean memory distance %.4g\n", map_mean, mem_mean);
  const double ratio = map_mean / std::max(mem_mean, 1e-12);
  evaluate(queries, {"reference (all weights 1)", {1, 1, 1, 1, 1}});
  auto run = [&](const std::string& name, Standardise st, double param) {
    Variant v{name, {1, 1, 1, 1, 1}};
    v.standardise = st;
    v.param = param;
    evaluate(queries, v);
    v.pooling = Pooling::kMaxMinusP90;
    v.name += ", max - p90";
    evaluate(queries, v);
  };
  run("memory alone", Standardise::kMemoryAlone, 1);
  for (double f : {0.5, 1.0, 2.0}) {
    const std::string k = std::to_string(f).substr(0, 3);
    run("map + " + k + " memory (equal means)", Standardise::kMemorySum, f * ratio);
    run("sqrt(map x " + k + " memory)", Standardise::kMemoryProduct, f * ratio);
    run("min(map, " + k + " memory)", Standardise::kMemoryMin, f * ratio);
  }
}

// A trained model as the studies use it: its record, its Gaussians on the device with a
// renderer, and the object at the model's size with its reference views by name.
struct StudyModel {
  StudyModel(const gpu::Context& ctx, const MadSimObject& object, const fs::path& model_dir)
      : info(pipeline::read_model_info(model_dir)),
        model(splat::read_ply(pipeline::point_cloud_path(model_dir))),
        device_model(ctx),
        renderer(ctx),
        at_model(at_load_size(object, std::max(info.camera.width, info.camera.height))) {
    device_model.upload(model);
    for (const ReferenceView& r : at_model.references) by_name[r.name] = &r;
  }
  const pipeline::ModelInfo info;
  const splat::GaussianModel model;
  render::DeviceModel device_model;
  render::Renderer renderer;
  const MadSimObject at_model;
  std::map<std::string, const ReferenceView*> by_name;  // into at_model.references
};

// Calibrates the expected error on the model's reference views (training and held out, as
// `train` would), renders it at each query's true pose, and compares standardisations.
void expected_error_study(const gpu::Context& ctx, scoring::Scorer& scorer, const MadSimObject& object,
                          const fs::path& model_dir, std::vector<Query>& queries) {
  StudyModel study_model(ctx, object, model_dir);
  auto& [info, model, device_model, renderer, at_model, by_name] = study_model;
  auto calibrate = [&](const std::vector<std::string>& names) {
    scoring::ExpectedErrorAccumulator acc(ctx, model);
    for (const std::string& n : names) {
      const ReferenceView& r = *by_name.at(n);
      const Image image = load_rgb(at_model, r.image_path);
      const Image render = renderer.render(device_model, info.camera, r.cam_from_world).rgb;
      acc.add_view(info.camera, r.cam_from_world, scorer.anomaly_map(image, render));
    }
    return acc.result();
  };
  std::vector<std::string> all = info.sfm_references;
  all.insert(all.end(), info.holdout_references.begin(), info.holdout_references.end());
  const std::map<std::string, Pose> poses =
      pipeline::load_given_poses(object.root / "ground_truth" / "query_poses.json");
  for (const auto& [label, names] : std::vector<std::pair<std::string, std::vector<std::string>>>{
           {"held-out views", info.holdout_references}, {"all reference views", all}}) {
    if (names.empty()) continue;
    const scoring::ExpectedError e = calibrate(names);
    double mean = 0;
    for (float v : e.per_gaussian) mean += v / e.per_gaussian.size();
    const float scale = std::max(1e-6f, *std::max_element(e.per_gaussian.begin(), e.per_gaussian.end()));
    render::DeviceModel error_model(ctx);
    error_model.upload(scoring::expected_error_model(model, e, scale));
    render::RenderOptions ro;
    ro.background = Eigen::Vector3f::Constant(e.background / scale);
    double x_mean = 0;
    for (Query& q : queries) {
      const Image x = renderer.render(error_model, info.camera, poses.at(q.name), ro).rgb;
      std::vector<float> plane(std::size_t(x.width) * x.height);
      for (std::size_t p = 0; p < plane.size(); ++p) plane[p] = x.pixels[3 * p] * scale;
      q.expected = scoring::resize_bilinear(plane, x.height, x.width, kSize, kSize);
      x_mean += std::accumulate(q.expected.begin(), q.expected.end(), 0.0) / q.expected.size() / queries.size();
    }
    std::printf("expected error from %s (%d views): mean E_g %.4g, background %.4g, mean X %.4g\n", label.c_str(),
                e.views, mean, e.background, x_mean);
    evaluate(queries, {"reference (all weights 1)", {1, 1, 1, 1, 1}});
    for (double f : {0.25, 0.5, 1.0, 2.0, 4.0}) {
      Variant v{"map / (X + " + std::to_string(f).substr(0, 4) + " mean X)", {1, 1, 1, 1, 1}};
      v.standardise = Standardise::kDivide;
      v.param = f * x_mean;
      evaluate(queries, v);
      v.pooling = Pooling::kMaxMinusP90;
      v.name += ", max - p90";
      evaluate(queries, v);
    }
    for (double k : {0.5, 1.0, 2.0}) {
      Variant v{"map - " + std::to_string(k).substr(0, 3) + " X", {1, 1, 1, 1, 1}};
      v.standardise = Standardise::kSubtract;
      v.param = k;
      evaluate(queries, v);
    }
  }
}

// Per-channel statistics of the photo-minus-render feature difference at good views (the
// model's own error in feature space): for each of the five reference terms (RGB, tap0 ..
// tap3) and the colour term's blurred CIELAB, the second moment E[d d^T] over every
// position of the calibration views.
constexpr int kWeighed = 6;
struct Whitening {
  std::array<Eigen::MatrixXd, kWeighed> moment;
  std::array<long, kWeighed> count{};
};

const scoring::Tensor& term_tensor(const scoring::DeviceFeatures& f, const scoring::Tensor& rgb, int term) {
  return term == 0 ? rgb : f.taps[term - 1];
}

void accumulate_moments(Whitening& w, const scoring::Tensor& a, const scoring::Tensor& b, int term) {
  const int c = a.channels;
  if (w.moment[term].size() == 0) w.moment[term] = Eigen::MatrixXd::Zero(c, c);
  Eigen::MatrixXd d(c, Eigen::Index(a.plane_size()));
  for (int k = 0; k < c; ++k)
    for (std::size_t p = 0; p < a.plane_size(); ++p) d(k, Eigen::Index(p)) = double(a.plane(k)[p]) - b.plane(k)[p];
  w.moment[term] += d * d.transpose();
  w.count[term] += long(a.plane_size());
}

// How the difference is weighed per channel: kDiagonal divides each channel's squared
// difference by its good-view variance raised to `power`; kFull is the Mahalanobis form
// d^T (S + lambda tr(S)/C I)^-1 d. Both are rescaled so that their mean over the
// calibration views equals the unweighted term's (the other terms keep their balance).
enum class WhitenKind { kNone, kDiagonal, kFull };

struct Weighing {
  std::array<Eigen::MatrixXf, kWeighed> matrix;  // C x C (diagonal for kDiagonal)
};

Weighing make_weighing(const Whitening& w, WhitenKind kind, double power_or_lambda) {
  Weighing out;
  for (int t = 0; t < kWeighed; ++t) {
    const Eigen::MatrixXd s = w.moment[t] / double(std::max(1L, w.count[t]));
    const int c = int(s.rows());
    const double trace = s.trace();
    Eigen::MatrixXd m;
    if (kind == WhitenKind::kDiagonal) {
      m = Eigen::MatrixXd::Zero(c, c);
      for (int k = 0; k < c; ++k) m(k, k) = std::pow(std::max(s(k, k), 1e-6 * trace / c), -power_or_lambda);
    } else {
      const Eigen::MatrixXd reg = s + power_or_lambda * trace / c * Eigen::MatrixXd::Identity(c, c);
      m = reg.inverse();
      m = 0.5 * (m + m.transpose());
    }
    // Calibration mean of d^T M d is tr(M S); scale it to tr(S), the unweighted mean.
    m *= trace / std::max((m * s).trace(), 1e-30);
    out.matrix[t] = m.cast<float>();
  }
  return out;
}

std::vector<float> weighed_difference(const scoring::Tensor& a, const scoring::Tensor& b, const Eigen::MatrixXf& m) {
  const int c = a.channels;
  Eigen::MatrixXf d(c, Eigen::Index(a.plane_size()));
  for (int k = 0; k < c; ++k)
    for (std::size_t p = 0; p < a.plane_size(); ++p) d(k, Eigen::Index(p)) = a.plane(k)[p] - b.plane(k)[p];
  const Eigen::MatrixXf md = m * d;
  std::vector<float> out(a.plane_size());
  for (std::size_t p = 0; p < out.size(); ++p) out[p] = d.col(Eigen::Index(p)).dot(md.col(Eigen::Index(p)));
  return out;
}

// Weighs each channel of the photo-minus-render difference by how much the model itself
// gets it wrong at good views (calibrated on the held-out views, or on training views,
// at their known poses), and scores the default map (colour term w 5, map - p90) with it.
// How far whitening_study goes: the metric train records only, the colour rows, or
// everything (the tap rows too).
enum class WhitenRows { kMetric, kColour, kAll };

void whitening_study(const gpu::Context& ctx, scoring::Scorer& scorer, const MadSimObject& object,
                     const fs::path& model_dir, const std::vector<Pair>& pairs, WhitenRows rows) {
  StudyModel study_model(ctx, object, model_dir);
  auto& [info, model, device_model, renderer, at_model, by_name] = study_model;
  const scoring::InputSpec rgb_spec = scoring::imagenet_input(kSize);
  {
    // What train records: scoring::ColourErrorMoment over every 4th training view and the
    // held-out views, from the same inputs as the device map (antialiased resize to 224).
    const scoring::InputSpec unit{kSize, {0, 0, 0}, {1, 1, 1}};
    scoring::ColourErrorMoment moment;
    std::vector<std::string> names;
    for (std::size_t i = 0; i < info.sfm_references.size(); i += 4) names.push_back(info.sfm_references[i]);
    names.insert(names.end(), info.holdout_references.begin(), info.holdout_references.end());
    for (const std::string& n : names) {
      const ReferenceView& r = *by_name.at(n);
      const Image render = renderer.render(device_model, info.camera, r.cam_from_world).rgb;
      moment.add(scoring::lab_difference(scoring::prepare_input(load_rgb(at_model, r.image_path), unit),
                                         scoring::prepare_input(render, unit), 1.0f));
    }
    const scoring::ColourMetric m = moment.whitening();
    std::printf("train's colour_metric: [");
    for (int k = 0; k < 9; ++k) std::printf("%s%.9g", k ? ", " : "", m[k]);
    std::printf("]\n");
    if (rows == WhitenRows::kMetric) return;
  }
  auto calibrate = [&](const std::vector<std::string>& names) {
    Whitening w;
    for (const std::string& n : names) {
      const ReferenceView& r = *by_name.at(n);
      const Image image = load_rgb(at_model, r.image_path);
      const Image render = renderer.render(device_model, info.camera, r.cam_from_world).rgb;
      const scoring::DeviceFeatures fi = scorer.features(image), fr = scorer.features(render);
      const scoring::Tensor ri = scoring::prepare_input(image, rgb_spec), rr = scoring::prepare_input(render, rgb_spec);
      for (int t = 0; t < 5; ++t) accumulate_moments(w, term_tensor(fi, ri, t), term_tensor(fr, rr, t), t);
      accumulate_moments(w, lab_tensor(image, 1.0f), lab_tensor(render, 1.0f), 5);
    }
    return w;
  };
  std::vector<std::string> some_training;
  for (std::size_t i = 0; i < info.sfm_references.size(); i += 4) some_training.push_back(info.sfm_references[i]);
  const Whitening held = calibrate(info.holdout_references);
  const Whitening trained = calibrate(some_training);
  std::printf("calibrated on %zu held-out and %zu training views\n", info.holdout_references.size(), some_training.size());

  struct QueryFeatures {
    scoring::DeviceFeatures f;
    scoring::Tensor rgb, render_rgb, lab, render_lab;
    std::vector<float> colour;
  };
  std::vector<QueryFeatures> qf;
  for (const Pair& p : pairs)
    qf.push_back({scorer.features(p.query), scoring::prepare_input(p.query, rgb_spec),
                  scoring::prepare_input(p.render, rgb_spec), lab_tensor(p.query, 1.0f), lab_tensor(p.render, 1.0f),
                  scoring::colour_difference(rgb_tensor_224(p.query), rgb_tensor_224(p.render), 1.0f)});
  auto run = [&](const std::string& name, const Whitening* w, WhitenKind kind, double param, bool colour = false,
                 bool taps = true, double colour_weight = 5) {
    Weighing weighing;
    if (w) weighing = make_weighing(*w, kind, param);
    std::vector<Query> queries;
    for (std::size_t i = 0; i < pairs.size(); ++i) {
      const Pair& p = pairs[i];
      Query q{p.name, p.type, {}, p.mask};
      for (int t = 0; t < 5; ++t) {
        const scoring::Tensor& a = term_tensor(qf[i].f, qf[i].rgb, t);
        const scoring::Tensor& b = term_tensor(p.render_features, qf[i].render_rgb, t);
        const std::vector<float> d =
            w && taps ? weighed_difference(a, b, weighing.matrix[t]) : scoring::squared_difference(a, b);
        q.terms[t] = t == 0 ? d : scoring::resize_bilinear(d, a.height, a.width, kSize, kSize);
      }
      q.terms[5] = w && colour ? weighed_difference(qf[i].lab, qf[i].render_lab, weighing.matrix[5]) : qf[i].colour;
      for (int t = 6; t < kTerms; ++t) q.terms[t].assign(std::size_t(kSize) * kSize, 0.0f);
      queries.push_back(std::move(q));
    }
    Variant ref{name + ", reference map", {1, 1, 1, 1, 1}};
    evaluate(queries, ref);
    Variant def{name + ", default map", {1, 1, 1, 1, 1, colour_weight}};
    def.standardise = Standardise::kMinusP90;
    evaluate(queries, def);
  };
  run("unweighed", nullptr, WhitenKind::kNone, 0);
  const Whitening all_training = calibrate(info.sfm_references);
  Whitening both = trained;
  for (int t = 0; t < kWeighed; ++t) {
    both.moment[t] += held.moment[t];
    both.count[t] += held.count[t];
  }
  for (const auto& [label, cal] : {std::pair{"held-out", &held}, std::pair{"training/4", &trained},
                                   std::pair{"all training", &all_training}, std::pair{"training/4 + held-out", static_cast<const Whitening*>(&both)}}) {
    for (double cw : {5.0, 7.0})
      for (double lambda : {0.0, 0.1, 0.25}) {
        run(std::string("colour only, full lambda ") + std::to_string(lambda).substr(0, 4) + " " + label + ", w " +
                std::to_string(int(cw)),
            cal, WhitenKind::kFull, lambda, true, false, cw);
      }
    const Eigen::MatrixXd s = cal->moment[5] / double(cal->count[5]);
    std::printf("Lab second moment (%s): [%.3f %.3f %.3f; %.3f %.3f %.3f; %.3f %.3f %.3f]\n", label, s(0, 0), s(0, 1),
                s(0, 2), s(1, 0), s(1, 1), s(1, 2), s(2, 0), s(2, 1), s(2, 2));
  }
  if (rows == WhitenRows::kColour) return;
  for (int t = 0; t < kWeighed; ++t) {
    const Eigen::VectorXd v = held.moment[t].diagonal() / double(held.count[t]);
    std::printf("term %d: %ld channels, held-out variance min %.3g median %.3g max %.3g\n", t, long(v.size()),
                v.minCoeff(), [&] { std::vector<double> x(v.data(), v.data() + v.size()); std::nth_element(x.begin(), x.begin() + x.size() / 2, x.end()); return x[x.size() / 2]; }(),
                v.maxCoeff());
  }
  for (double power : {0.5, 1.0}) {
    run("diagonal^" + std::to_string(power).substr(0, 3) + " held-out", &held, WhitenKind::kDiagonal, power);
    run("diagonal^" + std::to_string(power).substr(0, 3) + " training", &trained, WhitenKind::kDiagonal, power);
  }
  for (double lambda : {0.01, 0.1, 1.0}) {
    run("full, lambda " + std::to_string(lambda).substr(0, 4) + " held-out", &held, WhitenKind::kFull, lambda);
    run("full, lambda " + std::to_string(lambda).substr(0, 4) + " training", &trained, WhitenKind::kFull, lambda);
  }
}

}  // namespace

int main(int argc, char** argv) {
  try {
    fs::path object_dir, eval_dir, weights, model_dir;
    bool inputs_study = false, memory = false, terms_study = false;
    std::optional<WhitenRows> whiten;
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      if (a == "--inputs" || a == "--memory" || a == "--terms") {
        (a == "--inputs" ? inputs_study : a == "--memory" ? memory : terms_study) = true;
        continue;
      }
      if (a == "--whiten" || a == "--whiten-colour" || a == "--colour-metric") {
        whiten = a == "--whiten" ? WhitenRows::kAll : a == "--whiten-colour" ? WhitenRows::kColour : WhitenRows::kMetric;
        continue;
      }
      if (i + 1 >= argc) throw Error("option " + a + " needs a value");
      if (a == "--object") object_dir = argv[++i];
      else if (a == "--eval") eval_dir = argv[++i];
      else if (a == "--weights") weights = argv[++i];
      else if (a == "--model") model_dir = argv[++i];
      else throw Error("unknown option " + a);
    }
    if (object_dir.empty() || eval_dir.empty()) throw Error("usage: study_scoring --object OBJ --eval EVAL_OUT [--inputs] [--model MODEL]");
    const MadSimObject object = open_madsim(object_dir);
    gpu::Context ctx;
    scoring::Scorer scorer(ctx, scoring::ScorerOptions{weights});
    const scoring::InputSpec rgb_spec = scoring::imagenet_input(kSize);

    // The renders' features do not depend on the inputs variant: computed once.
    std::vector<Pair> pairs;
    for (const QueryImage& qi : object.queries) {
      fs::path render_path = eval_dir / "renders" / qi.name;
      if (!fs::exists(render_path)) throw Error(render_path.string() + ": no render (run eval first)");
      Pair p{qi.name, qi.type, {}, to_rgb_over(read_image(render_path)), {}, pipeline::mask_224(object, qi)};
      p.query = resize_image(load_rgb(object, qi.image_path), p.render.width, p.render.height);
      p.render_features = scorer.features(p.render);
      pairs.push_back(std::move(p));
    }
    auto build = [&](const Inputs& in, bool extra = false) {
      std::vector<Query> out;
      for (const Pair& p : pairs) {
        const Image query = blur_image(p.query, in.query_sigma);
        const scoring::DeviceFeatures fq = scorer.features(query);
        Query q{p.name, p.type, {}, p.mask};
        q.terms[0] = scoring::squared_difference_min_shift(scoring::prepare_input(query, rgb_spec),
                                                           scoring::prepare_input(p.render, rgb_spec), in.shift[0]);
        for (int t = 0; t < 4; ++t) {
          const scoring::Tensor& a = fq.taps[t];
          q.terms[t + 1] = scoring::resize_bilinear(
              scoring::squared_difference_min_shift(a, p.render_features.taps[t], in.shift[t + 1]), a.height, a.width,
              kSize, kSize);
          if (extra)
            q.terms[t + 7] = scoring::resize_bilinear(cosine_distance(a, p.render_features.taps[t]), a.height, a.width,
                                                      kSize, kSize);
        }
        if (extra) {
          q.terms[5] = scoring::colour_difference(rgb_tensor_224(query), rgb_tensor_224(p.render), 1.0f);
          const scoring::Tensor ql = lab_tensor(query, 1.0f), rl = lab_tensor(p.render, 1.0f);
          q.terms[6] = scoring::squared_difference_min_shift(ql, rl, 1);
          q.terms[11] = scoring::squared_difference_min_shift(ql, rl, 2);
        } else {
          for (int t = 5; t < kTerms; ++t) q.terms[t].assign(std::size_t(kSize) * kSize, 0.0f);
        }
        out.push_back(std::move(q));
      }
      return out;
    };
    if (whiten) {
      if (model_dir.empty()) throw Error("--whiten needs --model (its held-out views calibrate the weighing)");
      whitening_study(ctx, scorer, object, model_dir, pairs, *whiten);
      return 0;
    }
    if (inputs_study) {
      const std::vector<Inputs> inputs{
          {"reference"},
          {"query sigma 0.5", 0.5f},
          {"query sigma 0.8", 0.8f},
          {"query sigma 1.2", 1.2f},
          {"shift rgb 1", 0, {1, 0, 0, 0, 0}},
          {"shift rgb 2", 0, {2, 0, 0, 0, 0}},
          {"shift rgb 2, s2 1", 0, {2, 1, 0, 0, 0}},
          {"shift rgb 2, s2 1, s4 1", 0, {2, 1, 1, 0, 0}},
          {"shift all 1", 0, {1, 1, 1, 1, 1}},
          {"shift rgb 2, s2 1, s4 1, s8 1", 0, {2, 1, 1, 1, 0}},
          {"sigma 0.8 + shift rgb 2, s2 1, s4 1", 0.8f, {2, 1, 1, 0, 0}},
      };
      std::printf("%zu queries of %s, renders from %s\n", pairs.size(), object_dir.c_str(), eval_dir.c_str());
      for (const Inputs& in : inputs) {
        const std::vector<Query> queries = build(in);
        evaluate(queries, {in.name + ", max", {1, 1, 1, 1, 1}});
        Variant p90{in.name + ", max - p90", {1, 1, 1, 1, 1}};
        p90.pooling = Pooling::kMaxMinusP90;
        evaluate(queries, p90);
      }
      return 0;
    }
    std::vector<Query> queries = build(Inputs{"reference"}, terms_study);
    std::printf("%zu queries of %s, renders from %s\n", queries.size(), object_dir.c_str(), eval_dir.c_str());
    if (memory) {
      if (model_dir.empty()) throw Error("--memory needs --model (its reference views form the memory)");
      memory_study(scorer, object, model_dir, pairs, queries);
      return 0;
    }
    if (!model_dir.empty()) {
      expected_error_study(ctx, scorer, object, model_dir, queries);
      return 0;
    }

    // Each term's mean over every test map, and its share of the reference sum.
    std::array<double, kTerms> mean{};
    for (const Query& q : queries)
      for (int t = 0; t < kTerms; ++t)
        mean[t] += std::accumulate(q.terms[t].begin(), q.terms[t].end(), 0.0) / q.terms[t].size() / queries.size();
    const double total = std::accumulate(mean.begin(), mean.begin() + 5, 0.0);  // the reference map's terms
    for (int t = 0; t < kTerms; ++t) std::printf("  %-11s mean %.4g (%.1f %% of the sum)\n", kTermNames[t], mean[t], 100 * mean[t] / total);

    if (terms_study) {
      auto scaled = [&](const std::string& name, std::array<double, kTerms> w, Pooling pool = Pooling::kMax) {
        // w in units of "equal mean to the reference map's mean".
        Variant v{name, {}};
        for (int t = 0; t < kTerms; ++t) v.weight[t] = w[t] == 0 ? 0 : w[t] * total / mean[t];
        v.pooling = pool;
        evaluate(queries, v);
      };
      evaluate(queries, {"reference (all weights 1)", {1, 1, 1, 1, 1}});
      for (int t = 5; t < kTerms; ++t) {
        std::array<double, kTerms> w{};
        w[t] = 1;
        scaled(std::string(kTermNames[t]) + " alone", w);
      }
      scaled("cos taps, equal", {0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1});
      // The default map (Lab w 5, map - p90) with the Lab term's final blur narrowed, and
      // with the whole map's final blur narrowed.
      for (float cs : {0.0f, 1.0f, 2.0f}) {
        for (float ms : {4.0f, 2.0f}) {
          Variant v{"default, colour final blur " + (cs > 0 ? std::to_string(cs).substr(0, 3) : std::string("as map")) +
                        ", map blur " + std::to_string(ms).substr(0, 3),
                    {1, 1, 1, 1, 1}};
          v.weight[5] = 5;
          v.standardise = Standardise::kMinusP90;
          v.colour_final_sigma = cs;
          v.sigma = ms;
          v.taps = ms == 4.0f ? scoring::kBlurTaps : 9;
          evaluate(queries, v);
        }
      }
      // Fixed weights on the Lab term (what a product default can use), with shift tolerance.
      for (int t : {5, 6, 11})
        for (double w : {5.0, 7.0}) {
          Variant v{"reference + " + std::to_string(w).substr(0, 4) + " " + kTermNames[t], {1, 1, 1, 1, 1}};
          v.weight[t] = w;
          evaluate(queries, v);
          Variant p = v;
          p.pooling = Pooling::kMaxMinusP90;
          p.name += ", max - p90";
          evaluate(queries, p);
          Variant m = v;
          m.standardise = Standardise::kMinusP90;
          m.name += ", map - p90";
          evaluate(queries, m);
        }
      return 0;
    }
    std::vector<Variant> variants{{"reference (all weights 1)", {1, 1, 1, 1, 1}}};
    for (int t = 0; t < 5; ++t) {
      Variant v{std::string(kTermNames[t]) + " alone", {0, 0, 0, 0, 0}};
      v.weight[t] = 1;
      variants.push_back(v);
    }
    for (int t = 0; t < 5; ++t) {
      Variant v{std::string("without ") + kTermNames[t], {1, 1, 1, 1, 1}};
      v.weight[t] = 0;
      variants.push_back(v);
    }
    Variant equal{"equal means", {}};
    for (int t = 0; t < 5; ++t) equal.weight[t] = 1.0 / mean[t];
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
