// Initialisation and small helpers of the trainer: point-cloud and random initial models,
// the scene extent, the sparse-view reference subset.
#include <algorithm>
#include <cmath>
#include <numeric>

#include "engine/core/error.hpp"
#include "engine/core/rng.hpp"
#include "engine/train/trainer.hpp"

namespace splatpose::train {

namespace {
constexpr double kC0 = splat::kShC0;

// Mean squared distance of every point to its 3 nearest others (fewer if there are fewer),
// with a k-d tree (median splits on the widest axis): robust to clustered, flat and
// outlying clouds alike.
class KdTree {
 public:
  explicit KdTree(const std::vector<Eigen::Vector3f>& pts) : pts_(pts), index_(pts.size()) {
    std::iota(index_.begin(), index_.end(), 0u);
    nodes_.reserve(4 * pts.size() / kLeaf + 4);
    build(0, std::uint32_t(pts.size()));
  }

  // Squared distances of the (up to) 3 nearest points other than `self`, ascending.
  void nearest3(std::uint32_t self, double best[3]) const {
    best[0] = best[1] = best[2] = INFINITY;
    search(0, pts_[self].cast<double>(), self, best);
  }

 private:
  static constexpr std::uint32_t kLeaf = 8;
  struct Node {
    std::uint32_t begin = 0, end = 0;  // index_ range
    std::uint32_t left = 0, right = 0;  // children; 0 = leaf (the root is nobody's child)
    int axis = 0;
    float split = 0;
  };

  std::uint32_t build(std::uint32_t begin, std::uint32_t end) {
    const std::uint32_t id = std::uint32_t(nodes_.size());
    nodes_.push_back({begin, end});
    if (end - begin <= kLeaf) return id;
    Eigen::Vector3f lo = pts_[index_[begin]], hi = lo;
    for (std::uint32_t i = begin; i < end; ++i) {
      lo = lo.cwiseMin(pts_[index_[i]]);
      hi = hi.cwiseMax(pts_[index_[i]]);
    }
    int axis = 0;
    (hi - lo).maxCoeff(&axis);
    const std::uint32_t mid = begin + (end - begin) / 2;
    std::nth_element(index_.begin() + begin, index_.begin() + mid, index_.begin() + end,
                     [&](std::uint32_t x, std::uint32_t y) { return pts_[x][axis] < pts_[y][axis]; });
    const float split = pts_[index_[mid]][axis];
    const std::uint32_t left = build(begin, mid), right = build(mid, end);
    nodes_[id].axis = axis;
    nodes_[id].split = split;
    nodes_[id].left = left;
    nodes_[id].right = right;
    return id;
  }

  void search(std::uint32_t id, const Eigen::Vector3d& q, std::uint32_t self, double best[3]) const {
    const Node& n = nodes_[id];
    if (n.left == 0) {
      for (std::uint32_t i = n.begin; i < n.end; ++i) {
        const std::uint32_t j = index_[i];
        if (j == self) continue;
        double d = (pts_[j].cast<double>() - q).squaredNorm();
        if (d >= best[2]) continue;
        best[2] = d;
        if (best[2] < best[1]) std::swap(best[2], best[1]);
        if (best[1] < best[0]) std::swap(best[1], best[0]);
      }
      return;
    }
    const double delta = q[n.axis] - double(n.split);
    // Left holds coordinates <= split, right >= split (nth_element), so the plane bounds both.
    const std::uint32_t near = delta < 0 ? n.left : n.right, far = delta < 0 ? n.right : n.left;
    search(near, q, self, best);
    if (delta * delta < best[2]) search(far, q, self, best);
  }

  const std::vector<Eigen::Vector3f>& pts_;
  std::vector<std::uint32_t> index_;
  std::vector<Node> nodes_;
};

std::vector<double> mean_sq_dist_3nn(const std::vector<Eigen::Vector3f>& xyz) {
  const std::size_t n = xyz.size();
  std::vector<double> out(n, 0.0);
  if (n < 2) return out;
  const KdTree tree(xyz);
  const std::size_t want = std::min<std::size_t>(3, n - 1);
  for (std::size_t i = 0; i < n; ++i) {
    double best[3];
    tree.nearest3(std::uint32_t(i), best);
    double sum = 0;
    for (std::size_t k = 0; k < want; ++k) sum += best[k];
    out[i] = sum / double(want);
  }
  return out;
}
}  // namespace

splat::GaussianModel init_from_points(const std::vector<Eigen::Vector3f>& xyz, const std::vector<Eigen::Vector3f>& rgb) {
  if (xyz.size() != rgb.size())
    throw Error("initial points: " + std::to_string(xyz.size()) + " positions but " + std::to_string(rgb.size()) +
                " colours");
  if (xyz.empty()) throw Error("initial points: the point cloud is empty");
  for (const auto& p : xyz)
    if (!p.allFinite()) throw Error("initial points: a position is NaN or infinite");
  splat::GaussianModel model;
  model.resize(xyz.size());
  model.sh_degree = 0;
  const std::vector<double> d2 = mean_sq_dist_3nn(xyz);
  const float opacity_logit = float(std::log(0.1 / 0.9));
  for (std::size_t g = 0; g < xyz.size(); ++g) {
    const float log_scale = float(std::log(std::sqrt(std::max(d2[g], 1e-7))));
    for (int c = 0; c < 3; ++c) {
      model.positions[3 * g + c] = xyz[g][c];
      model.log_scales[3 * g + c] = log_scale;
      model.sh_dc[3 * g + c] = float((double(rgb[g][c]) - 0.5) / kC0);
    }
    model.opacity_logits[g] = opacity_logit;  // rotation (1, 0, 0, 0) and rest 0 from resize()
  }
  return model;
}

splat::GaussianModel init_random(const Eigen::Vector3f& center, float radius, std::size_t count, std::uint64_t seed) {
  if (count == 0) throw Error("random initialisation: zero points requested");
  if (!(radius > 0) || !std::isfinite(radius)) throw Error("random initialisation: the radius must be positive");
  Rng rng = Rng::sequence(seed ^ 0x5eed5eed5eed5eedull);
  std::vector<Eigen::Vector3f> xyz, rgb;
  xyz.reserve(count);
  rgb.reserve(count);
  while (xyz.size() < count) {
    const Eigen::Vector3d u(2 * rng.uniform() - 1, 2 * rng.uniform() - 1, 2 * rng.uniform() - 1);
    if (u.squaredNorm() > 1) continue;  // rejection keeps the ball uniform
    xyz.push_back(center + (radius * u).cast<float>());
    Eigen::Vector3f c;
    for (int k = 0; k < 3; ++k) c[k] = float(0.5 + kC0 * rng.uniform() / 255.0);
    rgb.push_back(c);
  }
  return init_from_points(xyz, rgb);
}

float scene_extent(const std::vector<TrainingView>& views) {
  if (views.empty()) throw Error("scene extent: no views");
  Eigen::Vector3d mean = Eigen::Vector3d::Zero();
  for (const auto& v : views) mean += v.cam_from_world.center();
  mean /= double(views.size());
  double max_d = 0;
  for (const auto& v : views) max_d = std::max(max_d, (v.cam_from_world.center() - mean).norm());
  return max_d > 1e-9 ? float(1.1 * max_d) : 1.0f;
}

std::vector<int> choose_reference_subset(int count, double fraction, std::uint64_t seed) {
  if (count < 1) throw Error("reference subset: no references to choose from");
  if (!(fraction > 0 && fraction <= 1)) throw Error("reference subset: --ref-fraction must be in (0, 1]");
  const int k = std::clamp(int(std::lround(fraction * count)), 1, count);
  std::vector<int> all(static_cast<std::size_t>(count));
  std::iota(all.begin(), all.end(), 0);
  Rng rng = Rng::sequence(seed ^ 0x2ef5ac7e0ull);
  for (int i = count - 1; i > 0; --i) {  // Fisher-Yates with our own generator: same on every platform
    const int j = int(rng.below(std::uint64_t(i + 1)));
    std::swap(all[std::size_t(i)], all[std::size_t(j)]);
  }
  all.resize(std::size_t(k));
  std::sort(all.begin(), all.end());
  return all;
}

}  // namespace splatpose::train
