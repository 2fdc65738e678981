// SfM needs texture: SIFT must find enough keypoints on a 400 px synthetic reference view.
#include <gtest/gtest.h>
#include <algorithm>
#include <filesystem>
#include <opencv2/features2d.hpp>
#include <opencv2/core.hpp>

#include "engine/dataset/madsim.hpp"
#include "assets/synth/synth.hpp"
#include "testkit/testkit.hpp"

namespace fs = std::filesystem;
using namespace splatpose;

// Five views spread over the rig (top and bottom included); the median view must reach
// 500 keypoints and none may be nearly blank.
TEST(SynthSift, EnoughKeypointsOn400pxReferences) {
  const fs::path dir = testkit::temp_dir("obj");
  synth::SynthOptions o;
  o.out = dir;
  o.seed = 11;
  o.size = 400;
  o.views = 5;
  o.queries = 0;
  synth::generate_object(o);
  const MadSimObject obj = open_madsim(dir);
  ASSERT_EQ(obj.references.size(), 5u);
  ASSERT_EQ(obj.file_width, 400);
  cv::Ptr<cv::SIFT> sift = cv::SIFT::create();
  std::vector<int> counts;
  for (const ReferenceView& v : obj.references) {
    // 8-bit grey as a feature extractor would see the file (Rec. 601 luma).
    const Image rgb = load_rgb(obj, v.image_path);
    cv::Mat grey(rgb.height, rgb.width, CV_8UC1);
    for (int y = 0; y < rgb.height; ++y)
      for (int x = 0; x < rgb.width; ++x)
        grey.at<unsigned char>(y, x) = cv::saturate_cast<unsigned char>(
            255.0f * (0.299f * rgb.at(x, y, 0) + 0.587f * rgb.at(x, y, 1) + 0.114f * rgb.at(x, y, 2)));
    std::vector<cv::KeyPoint> keypoints;
    sift->detect(grey, keypoints);
    counts.push_back(int(keypoints.size()));
    EXPECT_GE(keypoints.size(), 100u) << v.name;
    RecordProperty(v.name, int(keypoints.size()));
    std::printf("%s: %zu SIFT keypoints\n", v.name.c_str(), keypoints.size());
  }
  std::sort(counts.begin(), counts.end());
  EXPECT_GE(counts[2], 500) << "median view";
}
