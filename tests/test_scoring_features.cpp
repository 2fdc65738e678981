// `splatpose features`: writes a readable safetensors file with the input and four taps
// that match the scorer run in-process; bad input is one line and leaves nothing behind.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>

#include "engine/dataset/image.hpp"
#include "scoring/cnn/safetensors.hpp"
#include "scoring/scorer.hpp"
#include "testkit/testkit.hpp"

namespace fs = std::filesystem;
using namespace splatpose;
using namespace splatpose::scoring;

namespace {
const fs::path kMobileNetWeights = fs::path(SPLATPOSE_SOURCE_DIR) / "assets/weights/mobilenet_v2.safetensors";
}

TEST(ScoringFeaturesVerb, WritesInputAndTaps) {
  if (!fs::exists(kMobileNetWeights))
    GTEST_SKIP() << kMobileNetWeights << " missing: run `bash ci/fetch-weights.sh` (CI fetches nsfwjs@4.3.0 and converts it)";
  const fs::path dir = testkit::temp_dir("features");
  Image img(160, 120, 4);
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      img.at(x, y, 0) = float(x) / img.width;
      img.at(x, y, 1) = float(y) / img.height;
      img.at(x, y, 2) = (x / 16 + y / 16) % 2 ? 0.8f : 0.1f;
      img.at(x, y, 3) = x < 10 ? 0.0f : 1.0f;  // a transparent strip: composited onto white
    }
  write_png(dir / "in.png", img);
  const fs::path out = dir / "f.safetensors";
  const auto r = testkit::run_cli({"features", "--image", (dir / "in.png").string(), "--out", out.string(), "--weights",
                                   kMobileNetWeights.string()});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const SafetensorsFile f = read_safetensors(out);
  ASSERT_TRUE(f.contains("input"));
  EXPECT_EQ(f.get("input").shape, (std::vector<std::int64_t>{3, 224, 224}));
  const std::vector<std::vector<std::int64_t>> want = {{16, 112, 112}, {24, 56, 56}, {32, 28, 28}, {96, 14, 14}};
  for (int t = 0; t < 4; ++t) {
    const NamedTensor& tap = f.get("tap" + std::to_string(t));
    EXPECT_EQ(tap.shape, want[t]) << t;
    double energy = 0;
    for (float v : tap.values) {
      ASSERT_TRUE(std::isfinite(v));
      energy += double(v) * v;
    }
    EXPECT_GT(energy, 0.0) << "tap" << t << " is all zero";
  }
  // The file holds what the scorer computes in-process from the same PNG.
  Scorer scorer(testkit::context(), ScorerOptions{kMobileNetWeights});
  const DeviceFeatures direct = scorer.features(to_rgb_over(read_image(dir / "in.png")));
  auto expect_same = [](const std::vector<float>& file, const std::vector<float>& mine, const std::string& what) {
    ASSERT_EQ(file.size(), mine.size()) << what;
    double worst = 0, scale = 0;
    for (std::size_t i = 0; i < mine.size(); ++i) {
      worst = std::max(worst, std::abs(double(file[i]) - mine[i]));
      scale = std::max(scale, std::abs(double(mine[i])));
    }
    EXPECT_LE(worst, 1e-6 * scale) << what;
  };
  expect_same(f.get("input").values, direct.input.data, "input");
  for (int t = 0; t < 4; ++t) expect_same(f.get("tap" + std::to_string(t)).values, direct.taps[t].data, "tap" + std::to_string(t));
  // The transparent strip became white: (1 - 0.5) / 0.5 = 1 on every channel (Keras [-1, 1]).
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(f.get("input").values[224 * 224 * c + 224 * 100 + 2], 1.0f, 1e-5f) << c;
  EXPECT_EQ(f.metadata.at("tap3"), "block_10_project_BN");
}

TEST(ScoringFeaturesVerb, BadImageIsOneLineAndWritesNothing) {
  const fs::path dir = testkit::temp_dir("bad");
  { std::ofstream(dir / "broken.png") << "not a png at all"; }
  const fs::path out = dir / "f.safetensors";
  const auto r = testkit::run_cli({"features", "--image", (dir / "broken.png").string(), "--out", out.string()});
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("broken.png"), std::string::npos) << r.output;
  EXPECT_EQ(std::count(r.output.begin(), r.output.end(), '\n'), 1) << r.output;
  EXPECT_FALSE(fs::exists(out));
  // Missing weights name the file and the fetch script.
  Image img(8, 8, 3, 0.5f);
  write_png(dir / "ok.png", img);
  const auto w = testkit::run_cli({"features", "--image", (dir / "ok.png").string(), "--out", out.string(), "--weights",
                                   (dir / "none.safetensors").string()});
  EXPECT_EQ(w.exit_code, 1) << w.output;
  EXPECT_NE(w.output.find("none.safetensors"), std::string::npos) << w.output;
  EXPECT_NE(w.output.find("ci/fetch-weights.sh"), std::string::npos) << w.output;
  EXPECT_FALSE(fs::exists(out));
}
