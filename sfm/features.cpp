#include "sfm/features.hpp"

#include <mutex>
#include <numeric>
#include <tuple>

#include <opencv2/features2d.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cmath>

namespace splatpose::sfm {

static cv::Mat grey_u8(const Image& rgb) {
  cv::Mat grey(rgb.height, rgb.width, CV_8UC1);
  for (int y = 0; y < rgb.height; ++y) {
    unsigned char* row = grey.ptr<unsigned char>(y);
    for (int x = 0; x < rgb.width; ++x)
      row[x] = cv::saturate_cast<unsigned char>(
          255.0f * (0.299f * rgb.at(x, y, 0) + 0.587f * rgb.at(x, y, 1) + 0.114f * rgb.at(x, y, 2)));
  }
  return grey;
}

// The part of the image SIFT can find anything in: the bounding box of the pixels whose 3x3
// neighbourhood is not flat, widened by kContentMargin and with its corner on a multiple of
// kContentAlign. Within the margin the background is flat, so the pyramid's blur (which
// reflects at the crop's edge) and the descriptor windows see the same values as in the whole
// image, and the aligned corner keeps each octave's decimation grid: the features are those
// of the whole image up to the coarsest octaves. An image that is nowhere flat (a textured
// or noisy background) is searched whole.
static constexpr int kContentMargin = 48, kContentAlign = 16;
static cv::Rect content_box_of(const cv::Mat& grey) {
  cv::Mat lo, hi;
  cv::erode(grey, lo, cv::Mat());
  cv::dilate(grey, hi, cv::Mat());
  cv::Mat busy = (hi - lo) > 1;
  std::vector<cv::Point> where;
  cv::findNonZero(busy, where);
  if (where.empty()) return {0, 0, grey.cols, grey.rows};
  const cv::Rect b = cv::boundingRect(where);
  const int x0 = std::max(0, (b.x - kContentMargin) / kContentAlign * kContentAlign);
  const int y0 = std::max(0, (b.y - kContentMargin) / kContentAlign * kContentAlign);
  const int x1 = std::min(grey.cols, b.x + b.width + kContentMargin);
  const int y1 = std::min(grey.rows, b.y + b.height + kContentMargin);
  return {x0, y0, x1 - x0, y1 - y0};
}

cv::Rect content_box(const Image& rgb) { return content_box_of(grey_u8(rgb)); }

static Eigen::Vector3f sample_rgb(const Image& rgb, float u, float v) {
  // Nearest pixel to continuous (u, v): pixel i covers [i, i + 1).
  const int x = std::clamp(int(std::floor(u)), 0, rgb.width - 1);
  const int y = std::clamp(int(std::floor(v)), 0, rgb.height - 1);
  return {rgb.at(x, y, 0), rgb.at(x, y, 1), rgb.at(x, y, 2)};
}

// OpenCV 4.6 SIFT doubles the image with a pixel-centre-aligned resize, so upsampled pixel x sits at
// source pixel-centre coordinate x / 2 - 0.25, but it reports keypoints at x / 2: its positions are
// 0.25 px too large in OpenCV's integer-centre convention. Continuous = pt - 0.25 + 0.5. (Pinned by
// the blob test in tests/test_sfm.cpp; OpenCV 4.8 changed the upsampling.)
static constexpr float kOpenCvSiftOffset = 0.25f;

Features extract_features(const Image& rgb, int max_features, double contrast) {
  Features f;
  if (rgb.empty() || rgb.channels != 3) return f;
  thread_local cv::Ptr<cv::SIFT> sift;
  thread_local int sift_max = -1;
  thread_local double sift_contrast = -1;
  if (!sift || sift_max != max_features || sift_contrast != contrast) {
    sift = cv::SIFT::create(std::max(0, max_features), 3, contrast, 10, 1.6);
    sift_max = max_features;
    sift_contrast = contrast;
  }
  std::vector<cv::KeyPoint> kps;
  cv::Mat desc;
  const cv::Mat grey = grey_u8(rgb);
  const cv::Rect box = content_box_of(grey);
  sift->detectAndCompute(grey(box), cv::noArray(), kps, desc);
  for (cv::KeyPoint& k : kps) k.pt += cv::Point2f(float(box.x), float(box.y));
  if (kps.empty()) return f;
  // OpenCV finds keypoints on several threads, so their order (and which of equal responses
  // survive the cap) varies from run to run, and RANSAC samples by index: order them by
  // response, then position, scale and angle, so the same image gives the same features.
  std::vector<int> order(kps.size());
  std::iota(order.begin(), order.end(), 0);
  std::sort(order.begin(), order.end(), [&](int a, int b) {
    const cv::KeyPoint &p = kps[std::size_t(a)], &q = kps[std::size_t(b)];
    return std::tie(q.response, p.pt.y, p.pt.x, p.size, p.angle, p.octave) <
           std::tie(p.response, q.pt.y, q.pt.x, q.size, q.angle, q.octave);
  });
  // nfeatures can keep a few more on ties; cap exactly.
  const int n = max_features > 0 ? std::min<int>(int(kps.size()), max_features) : int(kps.size());
  f.descriptors.create(n, 128, CV_8U);
  f.xy.reserve(n);
  for (int r = 0; r < n; ++r) {
    const int i = order[std::size_t(r)];
    const cv::KeyPoint& k = kps[std::size_t(i)];
    const float u = k.pt.x + kOpenCvSiftOffset, v = k.pt.y + kOpenCvSiftOffset;
    f.xy.emplace_back(u, v);
    f.scale.push_back(0.5f * k.size);
    f.orientation.push_back(k.angle * float(M_PI / 180.0));
    f.rgb.push_back(sample_rgb(rgb, u, v));
    const float* d = desc.ptr<float>(i);
    double l1 = 0;
    for (int j = 0; j < 128; ++j) l1 += std::abs(d[j]);
    unsigned char* out = f.descriptors.ptr<unsigned char>(r);
    for (int j = 0; j < 128; ++j) {
      const double root = l1 > 0 ? std::sqrt(std::abs(d[j]) / l1) : 0.0;
      out[j] = cv::saturate_cast<unsigned char>(std::lround(512.0 * root));
    }
  }
  return f;
}

cv::Mat descriptors_as_float(const cv::Mat& u8) {
  cv::Mat out;
  u8.convertTo(out, CV_32F, 1.0 / 512.0);
  for (int i = 0; i < out.rows; ++i) {
    const double norm = cv::norm(out.row(i));
    if (norm > 0) out.row(i) /= norm;
  }
  return out;
}

std::vector<float> global_descriptor(const Image& rgb) {
  std::vector<float> g(kThumbSize, 0.0f);
  if (rgb.empty() || rgb.channels != 3) return g;
  cv::Mat inv(rgb.height, rgb.width, CV_32FC3);
  for (int y = 0; y < rgb.height; ++y) {
    float* row = inv.ptr<float>(y);
    for (int x = 0; x < rgb.width * 3; ++x) row[x] = 1.0f - rgb.pixels[size_t(y) * rgb.width * 3 + x];
  }
  cv::Mat small;
  cv::resize(inv, small, cv::Size(kThumbSide, kThumbSide), 0, 0, cv::INTER_AREA);
  double norm2 = 0;
  for (int y = 0; y < kThumbSide; ++y) {
    const float* row = small.ptr<float>(y);
    for (int x = 0; x < kThumbSide * 3; ++x) {
      g[size_t(y) * kThumbSide * 3 + x] = row[x];
      norm2 += double(row[x]) * row[x];
    }
  }
  if (norm2 < 1e-12) return std::vector<float>(kThumbSize, 0.0f);
  const float s = float(1.0 / std::sqrt(norm2));
  for (float& v : g) v *= s;
  return g;
}

DescriptorIndex::DescriptorIndex(cv::Mat float_descriptors, int trees) : data_(std::move(float_descriptors)) {
  if (data_.rows < 2) return;
  // FLANN picks its tree splits with the process-wide rand(): seeded here, the same
  // descriptors give the same trees (and matches) whatever ran before in the process, so a
  // query scores the same in eval, in detect and in a long-running serve. The lock keeps
  // indices built on several threads at once (SfM) from drawing from each other's sequence.
  static std::mutex seeding;
  std::lock_guard lock(seeding);
  cvflann::seed_random(0x5eed);
  index_ = std::make_unique<cv::flann::Index>(data_, cv::flann::KDTreeIndexParams(trees), cvflann::FLANN_DIST_L2);
}

void DescriptorIndex::knn(const cv::Mat& queries, int k, cv::Mat& indices, cv::Mat& dists, int checks) const {
  k = std::min(k, data_.rows);
  if (!index_ || queries.rows == 0 || k < 1) {
    indices = cv::Mat(queries.rows, std::max(k, 1), CV_32S, cv::Scalar(-1));
    dists = cv::Mat(queries.rows, std::max(k, 1), CV_32F, cv::Scalar(0));
    return;
  }
  // flann::Index::knnSearch is not const in OpenCV's API but only reads the tree.
  const_cast<cv::flann::Index&>(*index_).knnSearch(queries, indices, dists, k, cv::flann::SearchParams(checks));
}

std::vector<DescriptorIndex::Match> DescriptorIndex::match(const cv::Mat& queries, float ratio) const {
  std::vector<Match> out;
  if (!index_ || queries.rows == 0) return out;
  cv::Mat indices, dists;
  knn(queries, 2, indices, dists);
  const float r2 = ratio * ratio;
  for (int i = 0; i < queries.rows; ++i) {
    const int j = indices.at<int>(i, 0);
    const float d1 = dists.at<float>(i, 0), d2 = dists.at<float>(i, 1);
    if (j >= 0 && d1 < r2 * d2) out.push_back({i, j, d1});
  }
  return out;
}

}  // namespace splatpose::sfm
