#include "engine/pose/view_bank.hpp"

#include <Eigen/Geometry>
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <numeric>
#include <tuple>

#include "engine/core/error.hpp"
#include "engine/core/hash64.hpp"
#include "engine/core/stopwatch.hpp"

namespace splatpose::pose {

static Eigen::Vector3d direction(const Pose& p, const Eigen::Vector3d& centre) {
  return (p.center() - centre).normalized();
}

static double angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b) {
  return std::acos(std::clamp(a.dot(b), -1.0, 1.0));
}

std::vector<Pose> virtual_view_poses(const std::vector<Pose>& references, const Eigen::Vector3d& centre,
                                     const ViewBankOptions& options) {
  if (references.empty()) throw Error("a view bank needs at least one reference pose");
  std::vector<Eigen::Vector3d> dirs;
  for (const Pose& p : references) dirs.push_back(direction(p, centre));
  // How far the rig's views are apart: the largest angle from a reference to its nearest
  // neighbour (a rig with a hole, where a view failed or was never taken, keeps it covered).
  double widest_gap = 0;
  for (std::size_t i = 0; i < dirs.size(); ++i) {
    double g = M_PI;
    for (std::size_t j = 0; j < dirs.size(); ++j)
      if (j != i) g = std::min(g, angle(dirs[i], dirs[j]));
    widest_gap = std::max(widest_gap, g);
  }
  const double spacing = options.spacing_deg * M_PI / 180.0;
  // At least the spacing (references all from one side still get views around them), at
  // most a quarter turn (one reference does not stand for the far side of the part).
  const double reach = std::clamp(options.reach * widest_gap, spacing, M_PI / 2);

  const int n = std::max(1, int(std::ceil(4 * M_PI / (spacing * spacing))));
  const double golden = M_PI * (3.0 - std::sqrt(5.0));
  std::vector<Pose> out;
  for (int i = 0; i < n; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / n, r = std::sqrt(1.0 - z * z);
    const Eigen::Vector3d v(r * std::cos(golden * i), r * std::sin(golden * i), z);
    std::size_t nearest = 0;
    for (std::size_t j = 1; j < dirs.size(); ++j)
      if (dirs[j].dot(v) > dirs[nearest].dot(v)) nearest = j;
    if (angle(dirs[nearest], v) > reach) continue;
    // Orbit the nearest reference onto v about the centre: world points turn by `turn`,
    // the camera with them.
    const Eigen::Matrix3d turn = Eigen::Quaterniond::FromTwoVectors(dirs[nearest], v).toRotationMatrix();
    const Pose& ref = references[nearest];
    Pose p;
    p.R = ref.R * turn.transpose();
    const Eigen::Vector3d c = centre + turn * (ref.center() - centre);
    p.t = -p.R * c;
    out.push_back(p);
  }
  return out;
}

// The thumbnails' size for renders of `w` x `h`: the longer side `side`.
static std::pair<int, int> thumbnail_size(int w, int h, int side) {
  const double s = double(side) / std::max(w, h);
  return {std::max(1, int(std::lround(w * s))), std::max(1, int(std::lround(h * s)))};
}

std::vector<float> view_thumbnail(const Image& rgb, int width, int height) {
  if (rgb.channels != 3) throw Error("view_thumbnail needs an RGB image");
  const Image small = resize_image(rgb, width, height);
  std::vector<float> t(small.pixels.begin(), small.pixels.end());
  const double mean = std::accumulate(t.begin(), t.end(), 0.0) / double(t.size());
  double norm2 = 0;
  for (float& x : t) {
    x = float(x - mean);
    norm2 += double(x) * x;
  }
  // A flat image matches nothing (all zeros, correlation 0) rather than dividing by zero.
  const float s = norm2 > 1e-12 ? float(1.0 / std::sqrt(norm2)) : 0.0f;
  for (float& x : t) x *= s;
  return t;
}

ViewBank::ViewBank(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                   std::pair<int, int> render_size, const std::vector<Pose>& references, const Eigen::Vector3d& centre,
                   const ViewBankOptions& options)
    : poses_(virtual_view_poses(references, centre, options)),
      render_w_(render_size.first),
      render_h_(render_size.second) {
  const auto t0 = Clock::now();
  std::tie(thumb_w_, thumb_h_) = thumbnail_size(render_w_, render_h_, options.thumb_side);
  const Intrinsics small = camera.scaled_to(render_w_, render_h_);
  thumbs_.reserve(poses_.size());
  for (const Pose& p : poses_) thumbs_.push_back(view_thumbnail(renderer.render(model, small, p).rgb, thumb_w_, thumb_h_));
  build_ms_ = ms_since(t0);
}

std::vector<Pose> ViewBank::nearest(const Image& query, std::size_t k) const {
  // The query as the renders were made: at the render size, then the thumbnail's.
  const std::vector<float> q = view_thumbnail(resize_image(query, render_w_, render_h_), thumb_w_, thumb_h_);
  std::vector<float> score(poses_.size());
  for (std::size_t i = 0; i < poses_.size(); ++i)
    score[i] = std::inner_product(q.begin(), q.end(), thumbs_[i].begin(), 0.0f);
  std::vector<std::size_t> order(poses_.size());
  std::iota(order.begin(), order.end(), std::size_t(0));
  k = std::min(k, order.size());
  // Ties (identical thumbnails) keep the bank's order, so a query ranks the same every time.
  std::partial_sort(order.begin(), order.begin() + std::ptrdiff_t(k), order.end(),
                    [&](std::size_t a, std::size_t b) { return score[a] > score[b] || (score[a] == score[b] && a < b); });
  std::vector<Pose> out;
  for (std::size_t i = 0; i < k; ++i) out.push_back(poses_[order[i]]);
  return out;
}

// Layout: the magic line, the key's length and bytes, the view count and the render and
// thumbnail sizes (int32), each pose's R (row-major) and t (float64), each thumbnail
// (float32), in the host's byte order (the magic names it), then hash64 of all before it.
static const std::string kBankMagic = std::string("splatpose view bank 2 ") +
                                      (std::endian::native == std::endian::little ? "le" : "be") + "\n";

template <class T>
static void put(std::string& out, const T& v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof v);
}

std::string ViewBank::to_bytes(std::string_view key) const {
  std::string out(kBankMagic);
  put(out, std::int32_t(key.size()));
  out.append(key);
  for (std::int32_t v : {std::int32_t(poses_.size()), std::int32_t(render_w_), std::int32_t(render_h_),
                         std::int32_t(thumb_w_), std::int32_t(thumb_h_)})
    put(out, v);
  for (const Pose& p : poses_) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) put(out, p.R(r, c));
    for (int r = 0; r < 3; ++r) put(out, p.t(r));
  }
  for (const std::vector<float>& t : thumbs_) out.append(reinterpret_cast<const char*>(t.data()), t.size() * sizeof(float));
  put(out, hash64(out));
  return out;
}

std::optional<ViewBank> ViewBank::from_bytes(std::string_view bytes, std::string_view key,
                                             std::pair<int, int> render_size, const ViewBankOptions& options,
                                             std::string& why) {
  const auto t0 = Clock::now();
  auto refuse = [&](const char* reason) {
    why = reason;
    return std::nullopt;
  };
  if (bytes.substr(0, kBankMagic.size()) != kBankMagic) return refuse("not a view bank (or one of another version)");
  std::uint64_t sum = 0;
  if (bytes.size() < kBankMagic.size() + sizeof sum) return refuse("truncated");
  std::memcpy(&sum, bytes.data() + bytes.size() - sizeof sum, sizeof sum);
  bytes.remove_suffix(sizeof sum);
  if (hash64(bytes) != sum) return refuse("damaged (its checksum does not match)");
  std::size_t at = kBankMagic.size();
  auto take = [&](void* dst, std::size_t n) {
    if (bytes.size() - at < n) return false;
    std::memcpy(dst, bytes.data() + at, n);
    at += n;
    return true;
  };
  std::int32_t key_size = 0;
  if (!take(&key_size, sizeof key_size) || key_size < 0 || bytes.size() - at < std::size_t(key_size))
    return refuse("truncated");
  if (bytes.substr(at, std::size_t(key_size)) != key) return refuse("made from another model, camera or settings");
  at += std::size_t(key_size);
  std::int32_t n = 0, rw = 0, rh = 0, tw = 0, th = 0;
  for (std::int32_t* v : {&n, &rw, &rh, &tw, &th})
    if (!take(v, sizeof *v)) return refuse("truncated");
  const auto [want_tw, want_th] = thumbnail_size(render_size.first, render_size.second, options.thumb_side);
  if (rw != render_size.first || rh != render_size.second || tw != want_tw || th != want_th)
    return refuse("made at another render or thumbnail size");
  constexpr std::int32_t kMaxViews = 1 << 20;  // far above any bank: the size below cannot overflow
  if (n < 1 || n > kMaxViews) return refuse("holds an impossible number of views");
  const std::size_t thumb_floats = std::size_t(tw) * std::size_t(th) * 3;
  const std::size_t expected = at + std::size_t(n) * (12 * sizeof(double) + thumb_floats * sizeof(float));
  if (bytes.size() != expected) return refuse(bytes.size() < expected ? "truncated" : "has trailing bytes");
  ViewBank bank;
  bank.render_w_ = rw, bank.render_h_ = rh, bank.thumb_w_ = tw, bank.thumb_h_ = th;
  bank.poses_.resize(std::size_t(n));
  for (Pose& p : bank.poses_) {
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) take(&p.R(r, c), sizeof(double));
    for (int r = 0; r < 3; ++r) take(&p.t(r), sizeof(double));
    if (!p.R.allFinite() || !p.t.allFinite() || (p.R * p.R.transpose() - Eigen::Matrix3d::Identity()).norm() > 1e-6 ||
        p.R.determinant() < 0)
      return refuse("holds a pose that is not a rigid motion");
  }
  bank.thumbs_.assign(std::size_t(n), std::vector<float>(thumb_floats));
  for (std::vector<float>& t : bank.thumbs_) {
    take(t.data(), thumb_floats * sizeof(float));
    if (!std::all_of(t.begin(), t.end(), [](float x) { return std::isfinite(x); }))
      return refuse("holds a thumbnail that is not finite");
  }
  bank.build_ms_ = ms_since(t0);
  return bank;
}

}  // namespace splatpose::pose
