#include "assets/synth/plan.hpp"

#include <algorithm>
#include <cmath>

#include "engine/core/rng.hpp"
#include "engine/core/error.hpp"

namespace splatpose::synth {
namespace {

constexpr double kDeg = M_PI / 180.0;
constexpr double kAzimuthStep = 320.0 / 14.0 * kDeg;  // 22.86 degrees, as in MAD-Sim
constexpr double kMinRigDistance = 2.0 * kDeg;
constexpr double kMaxRoll = 8.0 * kDeg;

Vec3 to_vec3(const Eigen::Vector3d& v) { return {float(v.x()), float(v.y()), float(v.z())}; }

Eigen::Vector3d spherical(double polar, double azimuth, double radius) {
  return radius * Eigen::Vector3d(std::sin(polar) * std::cos(azimuth), std::sin(polar) * std::sin(azimuth),
                                  std::cos(polar));
}

// Parts of `object` still form as many pieces as before once `removed` are gone.
bool removal_keeps_whole(const LegoObject& object, const std::vector<std::uint8_t>& removed) {
  const int n = int(object.parts.size());
  auto count = [&](bool apply) {
    std::vector<int> comp(n, -1);
    int comps = 0;
    for (int s = 0; s < n; ++s) {
      if ((apply && removed[s]) || comp[s] >= 0) continue;
      std::vector<int> stack = {s};
      comp[s] = comps;
      while (!stack.empty()) {
        int u = stack.back();
        stack.pop_back();
        for (int v : object.parts[u].links)
          if (!(apply && removed[v]) && comp[v] < 0) comp[v] = comps, stack.push_back(v);
      }
      ++comps;
    }
    return std::make_pair(comps, comp);
  };
  const auto [before, comp_before] = count(false);
  const auto [after, comp_after] = count(true);
  std::vector<char> survives(before, 0);
  for (int i = 0; i < n; ++i)
    if (!removed[i]) survives[comp_before[i]] = 1;
  return after == std::count(survives.begin(), survives.end(), 1);
}

float srgb_contrast(Vec3 a, Vec3 b) {
  float m = 0;
  for (int k = 0; k < 3; ++k) m = std::max(m, std::fabs(linear_to_srgb(a[k]) - linear_to_srgb(b[k])));
  return m;
}

// A visible, not too grazing point of the good object in `view`.
bool pick_surface(const LegoObject& object, const View& view, Rng& rng, SurfacePoint& sp) {
  for (int i = 0; i < 400; ++i) {
    const double u = rng.uniform(0, view.K.width), v = rng.uniform(0, view.K.height);
    if (!surface_at(object, view, u, v, sp)) continue;
    const Vec3 to_cam = normalize(to_vec3(view.pose.center()) - sp.p);
    if (dot(sp.n, to_cam) > 0.25f) return true;
  }
  return false;
}

void frame_around(Vec3 n, double angle, Vec3& ax, Vec3& ay) {
  Vec3 helper = std::fabs(n.z) < 0.9f ? Vec3{0, 0, 1} : Vec3{1, 0, 0};
  Vec3 a = normalize(cross(helper, n)), b = cross(n, a);
  const float c = float(std::cos(angle)), s = float(std::sin(angle));
  ax = a * c + b * s;
  ay = b * c - a * s;
}

void draw_burrs(const LegoObject& object, const View& view, Rng& rng, double target_px, Defect& d) {
  SurfacePoint sp;
  if (!pick_surface(object, view, rng, sp)) return;
  const Primitive& host = object.scene.prims()[sp.prim];
  const float r = float(sp.depth / view.K.fx * std::sqrt(target_px / M_PI));
  Vec3 ax, ay;
  frame_around(sp.n, rng.uniform(0, 2 * M_PI), ax, ay);
  auto add = [&](Primitive p, Vec3 origin) {
    place(p, origin, ax, ay, sp.n);
    p.albedo = host.albedo;  // the same plastic, moulded wrong
    p.specular = host.specular;
    d.burrs.push_back(p);
  };
  switch (rng.range(0, 2)) {
    case 0: {  // blob
      const Vec3 radii{r, r * float(rng.uniform(0.6, 1.0)), r * float(rng.uniform(0.5, 0.9))};
      add(make_ellipsoid(radii), sp.p + sp.n * (radii.z * float(rng.uniform(0.0, 0.4))));
      break;
    }
    case 1: {  // spur with a rounded tip
      const float w = r * 0.55f, len = r * float(rng.uniform(1.2, 2.0));
      add(make_cylinder_z(w, -0.5f * w, len), sp.p);
      add(make_ellipsoid({w, w, w}), sp.p + sp.n * len);
      break;
    }
    default: {  // cluster of small lumps
      const int k = rng.range(2, 4);
      for (int i = 0; i < k; ++i) {
        const float a = float(2 * M_PI * (i + rng.uniform(0, 0.5)) / k), rr = r * float(rng.uniform(0.4, 0.6));
        add(make_ellipsoid({rr, rr, rr}), sp.p + (ax * std::cos(a) + ay * std::sin(a)) * (r * 0.6f) + sp.n * (rr * 0.2f));
      }
      break;
    }
  }
}

void draw_stain(const LegoObject& object, const View& view, Rng& rng, double target_px, Defect& d) {
  SurfacePoint sp;
  if (!pick_surface(object, view, rng, sp)) return;
  const Vec3 host = object.scene.prims()[sp.prim].albedo;
  const Vec3 to_cam = normalize(to_vec3(view.pose.center()) - sp.p);
  const float facing = std::max(0.3f, dot(sp.n, to_cam));
  Stain s;
  s.centre = sp.p;
  s.radius = float(sp.depth / view.K.fx * std::sqrt(target_px / M_PI) / std::sqrt(facing));
  s.wave_amp = float(rng.uniform(0.15, 0.4));
  for (int i = 0; i < 3; ++i) {
    s.wave_dir[i] = normalize(Vec3{float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)) + 1e-3f});
    s.wave_phase[i] = float(rng.uniform(0, 2 * M_PI));
  }
  // Kinds: dark, rust, ink and (less often) low-contrast; from the drawn one on, the first
  // that shows on this surface wins.
  const double pick = rng.uniform();
  const int first = pick < 0.3 ? 0 : (pick < 0.58 ? 1 : (pick < 0.85 ? 2 : 3));
  const float opacity = float(rng.uniform(0.8, 0.95)), darken = float(rng.uniform(0.35, 0.5));
  for (int k = 0; k < 4; ++k) {
    const int kind = (first + k) % 4;
    Stain t = s;
    switch (kind) {
      case 0: t.colour = {0.018f, 0.016f, 0.015f}; t.opacity = opacity; break;
      case 1: t.colour = {srgb_to_linear(0.55f), srgb_to_linear(0.26f), srgb_to_linear(0.09f)}; t.opacity = opacity; break;
      case 2: t.colour = {srgb_to_linear(0.10f), srgb_to_linear(0.12f), srgb_to_linear(0.45f)}; t.opacity = opacity; break;
      default: t.darken = darken; break;
    }
    const float need = kind == 3 ? 0.05f : 0.2f;
    if (srgb_contrast(stain_albedo(t, host), host) >= need) {
      d.stains.push_back(t);
      return;
    }
  }
}

void draw_missing(const LegoObject& object, const View& view, Rng& rng, double target_fraction, int size, Defect& d) {
  const int n = int(object.parts.size());
  d.removed.assign(n, 0);
  // Visible area per part from a small id buffer.
  const int w = std::min(size, 128);
  View small = view;
  small.K = view.K.scaled_to(w, w);
  const std::vector<int> ids = part_buffer(object, small);
  std::vector<int> count(n, 0);
  for (int id : ids)
    if (id >= 0) ++count[id];
  const double px = double(w) * w;
  const double lo = 1.5 * min_defect_pixels(size) / (double(size) * size);
  const double hi = 0.024;
  int best = -1;
  double best_score = 1e30;
  for (int i = 0; i < n; ++i) {
    const double f = count[i] / px;
    if (!object.parts[i].removable || f < lo || f > hi) continue;
    const double score = std::fabs(std::log(f / target_fraction)) + rng.uniform(0, 0.3);
    if (score < best_score) best_score = score, best = i;
  }
  if (best < 0) return;
  d.removed[best] = 1;
  // Sometimes a neighbour goes missing too.
  if (rng.chance(0.3)) {
    for (int j : object.parts[best].links) {
      const double f = (count[best] + count[j]) / px;
      if (count[j] == 0 || f > hi) continue;
      d.removed[j] = 1;
      if (removal_keeps_whole(object, d.removed)) break;
      d.removed[j] = 0;
    }
  }
}

}  // namespace

double camera_angle_x() { return 2.0 * std::atan(400.0 / kFocal800); }

Intrinsics intrinsics_for(int size) { return Intrinsics::from_fov_x(camera_angle_x(), size, size); }

RigSpan rig_span(const std::string& rig) {
  if (rig == "sphere") return {5.0 * kDeg, 175.0 * kDeg};
  if (rig == "hemisphere") return {5.0 * kDeg, 85.0 * kDeg};
  throw Error("unknown rig '" + rig + "' (sphere or hemisphere)");
}

Eigen::Vector3d rig_centre(int i, double radius, const RigSpan& span) {
  const int ring = i / kRigAzimuths, az = i % kRigAzimuths;
  const double polar = span.polar_min + ring * (span.polar_max - span.polar_min) / (kRigRings - 1);
  return spherical(polar, az * kAzimuthStep, radius);
}

std::vector<int> select_rig_views(int count, const RigSpan& span) {
  std::vector<int> chosen;
  if (count >= kRigViews) {
    for (int i = 0; i < kRigViews; ++i) chosen.push_back(i);
    return chosen;
  }
  std::vector<Eigen::Vector3d> dirs(kRigViews);
  for (int i = 0; i < kRigViews; ++i) dirs[i] = rig_centre(i, 1.0, span);
  std::vector<double> dist(kRigViews, 1e30);
  int next = 0;
  for (int k = 0; k < count; ++k) {
    chosen.push_back(next);
    int far = -1;
    for (int i = 0; i < kRigViews; ++i) {
      dist[i] = std::min(dist[i], (dirs[i] - dirs[next]).norm());
      if (far < 0 || dist[i] > dist[far]) far = i;  // ties: lowest index
    }
    next = far;
  }
  std::sort(chosen.begin(), chosen.end());
  return chosen;
}

Pose look_at(const Eigen::Vector3d& centre, const Eigen::Vector3d& target, double roll) {
  const Eigen::Vector3d f = (target - centre).normalized();
  Eigen::Vector3d right = f.cross(Eigen::Vector3d::UnitZ());
  if (right.norm() < 1e-9) right = Eigen::Vector3d::UnitX();
  right.normalize();
  Eigen::Vector3d up = right.cross(f);
  const double c = std::cos(roll), s = std::sin(roll);
  const Eigen::Vector3d r2 = c * right + s * up, u2 = -s * right + c * up;
  Eigen::Matrix4d c2w = Eigen::Matrix4d::Identity();
  c2w.block<3, 1>(0, 0) = r2;
  c2w.block<3, 1>(0, 1) = u2;
  c2w.block<3, 1>(0, 2) = -f;  // Blender cameras look down -z
  c2w.block<3, 1>(0, 3) = centre;
  return pose_from_blender_c2w(c2w);
}

int min_defect_pixels(int size) { return std::max(3, int(std::ceil(0.0004 * size * size))); }

bool defect_size_ok(int mask_pixels, int size) {
  return mask_pixels >= min_defect_pixels(size) && mask_pixels <= kMaxDefectFraction * size * size;
}

QueryPlan draw_query(const LegoObject& object, std::uint64_t seed, const std::string& type, int n, int attempt,
                     int size, const RigSpan& span) {
  const auto type_index = std::uint64_t(std::find(kQueryTypes.begin(), kQueryTypes.end(), type) - kQueryTypes.begin());
  Rng rng = Rng::stream(stream_key({seed, 0x9e5e7, type_index, std::uint64_t(n), std::uint64_t(attempt)}));
  QueryPlan plan;
  plan.type = type;
  plan.index = n;
  plan.attempt = attempt;
  plan.view.K = intrinsics_for(size);

  const double rmin = std::max(3.0, object.rig_radius - 0.4), rmax = std::min(4.0, object.rig_radius + 0.4);
  Eigen::Vector3d centre;
  for (int tries = 0;; ++tries) {
    const double az = rng.uniform(0, 2 * M_PI);
    const double polar = std::acos(rng.uniform(std::cos(span.polar_max), std::cos(span.polar_min)));
    centre = spherical(polar, az, rng.uniform(rmin, rmax));
    double nearest = 1e30;
    for (int i = 0; i < kRigViews; ++i) {
      const double c = std::clamp(centre.normalized().dot(rig_centre(i, 1.0, span)), -1.0, 1.0);
      nearest = std::min(nearest, std::acos(c));
    }
    if (nearest >= kMinRigDistance || tries > 1000) break;
  }
  const Eigen::Vector3d target(rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04), rng.uniform(-0.04, 0.04));
  plan.view.pose = look_at(centre, target, rng.uniform(-kMaxRoll, kMaxRoll));

  plan.defect.type = type;
  // Defect sizes: log-uniform over 0.12-1 % of the image (median near 0.35 %), raised at
  // small image sizes so that a defect still covers a few pixels.
  const double min_fraction = 1.5 * min_defect_pixels(size) / (double(size) * size);
  const double lo = std::min(0.02, std::max(0.0012, min_fraction)), hi = std::min(0.024, std::max(0.01, 3 * lo));
  const double target_fraction = rng.log_uniform(lo, hi);
  const double target_px = target_fraction * size * size;
  if (type == "Burrs") draw_burrs(object, plan.view, rng, target_px, plan.defect);
  else if (type == "Stains") draw_stain(object, plan.view, rng, target_px, plan.defect);
  else if (type == "Missing") draw_missing(object, plan.view, rng, target_fraction, size, plan.defect);
  return plan;
}

}  // namespace splatpose::synth
