#pragma once
// Internal to sfm/: the one local-feature extractor (references and queries alike), the global
// descriptor used for retrieval, and descriptor matching.
#include <opencv2/core.hpp>
#include <opencv2/flann.hpp>

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/image.hpp"

namespace splatpose::sfm {

// SIFT (OpenCV) on the Rec. 601 luma of an RGB image. Keypoint positions use the continuous
// convention of dataset/camera.hpp and COLMAP (pixel (i, j) centred at (i + 0.5, j + 0.5));
// features.cpp converts OpenCV's positions (see kOpenCvSiftOffset there). Descriptors are RootSIFT (L1-normalised,
// square-rooted) stored as uint8 = round(512 v), exactly the form COLMAP keeps in its
// database, so COLMAP and the in-process matcher compare the same numbers.
struct Features {
  std::vector<Eigen::Vector2f> xy;  // continuous pixel coordinates
  std::vector<float> scale;         // SIFT scale (px), for COLMAP's 4-column keypoints
  std::vector<float> orientation;   // radians
  cv::Mat descriptors;              // N x 128, CV_8U
  std::vector<Eigen::Vector3f> rgb; // image colour at each keypoint (for point colours)
  std::size_t size() const { return xy.size(); }
};
// SIFT's contrast threshold, on [0, 1] intensities. References use kReferenceContrast (OpenCV's
// default is 0.04): synthetic prints have soft edges and the ranking by response keeps the best
// max_features anyway. The localiser's first pass uses kQueryContrast: the keypoints between
// the two rarely match, and skipping them is a third of SIFT's time.
// Only content_box(rgb) is searched, the bounding box of the image's non-flat pixels with a
// flat margin (why that keeps the whole image's features: features.cpp).
constexpr double kReferenceContrast = 0.02, kQueryContrast = 0.03;
Features extract_features(const Image& rgb, int max_features, double contrast = kReferenceContrast);
cv::Rect content_box(const Image& rgb);  // the region extract_features searches

// uint8 RootSIFT -> float rows of unit L2 norm (for the FLANN matcher).
cv::Mat descriptors_as_float(const cv::Mat& u8);

// Global descriptor for retrieval: the image inverted (white background -> 0), area-resized to
// kThumbSide^2 RGB, L2-normalised. Cosine similarity then measures how well silhouettes and
// colour layouts overlap, which for object-centred views changes smoothly with viewing direction.
constexpr int kThumbSide = 32;
constexpr int kThumbSize = kThumbSide * kThumbSide * 3;
std::vector<float> global_descriptor(const Image& rgb);  // all zeros for a uniform white image

// A FLANN KD-tree over float descriptors; knn searches are read-only and may run concurrently.
class DescriptorIndex {
 public:
  explicit DescriptorIndex(cv::Mat float_descriptors, int trees = 4);
  // For each query row, the nearest row if it passes Lowe's ratio test: (query, train, squared L2).
  struct Match {
    int query, train;
    float distance2;
  };
  std::vector<Match> match(const cv::Mat& float_queries, float ratio) const;
  // k nearest rows of each query row, nearest first (rows of `indices`/`distances2`; -1 where fewer).
  void knn(const cv::Mat& float_queries, int k, cv::Mat& indices, cv::Mat& distances2, int checks = 64) const;
  int rows() const { return data_.rows; }

 private:
  cv::Mat data_;
  std::unique_ptr<cv::flann::Index> index_;
};

}  // namespace splatpose::sfm
