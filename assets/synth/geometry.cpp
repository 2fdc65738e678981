#include "assets/synth/geometry.hpp"

#include <algorithm>
#include <numeric>

namespace splatpose::synth {

Primitive make_box(Vec3 lo, Vec3 hi) {
  Primitive p;
  p.add_plane({1, 0, 0}, hi.x);
  p.add_plane({-1, 0, 0}, -lo.x);
  p.add_plane({0, 1, 0}, hi.y);
  p.add_plane({0, -1, 0}, -lo.y);
  p.add_plane({0, 0, 1}, hi.z);
  p.add_plane({0, 0, -1}, -lo.z);
  p.local_bounds.grow(lo);
  p.local_bounds.grow(hi);
  return p;
}

Primitive make_cylinder_z(float radius, float z0, float z1) {
  Primitive p;
  p.quadric = Quadric::CylinderZ;
  p.radii = {radius, radius, 1};
  p.add_plane({0, 0, 1}, z1);
  p.add_plane({0, 0, -1}, -z0);
  p.local_bounds.grow({-radius, -radius, z0});
  p.local_bounds.grow({radius, radius, z1});
  return p;
}

Primitive make_ellipsoid(Vec3 radii) {
  Primitive p;
  p.quadric = Quadric::Ellipsoid;
  p.radii = radii;
  p.local_bounds.grow(-radii);
  p.local_bounds.grow(radii);
  return p;
}

void place(Primitive& p, Vec3 origin, Vec3 ax, Vec3 ay, Vec3 az) {
  p.origin = origin;
  p.axis = {ax, ay, az};
}

Aabb Primitive::world_bounds() const {
  Aabb b;
  for (int i = 0; i < 8; ++i) {
    Vec3 c{(i & 1) ? local_bounds.hi.x : local_bounds.lo.x, (i & 2) ? local_bounds.hi.y : local_bounds.lo.y,
           (i & 4) ? local_bounds.hi.z : local_bounds.lo.z};
    b.grow(origin + dir_to_world(c));
  }
  return b;
}

bool intersect_primitive(const Primitive& p, const Ray& r, float tmin, float tmax, Hit& hit) {
  const Vec3 o = p.to_local(r.o), d = p.dir_to_local(r.d);
  float t_in = -1e30f, t_out = 1e30f;
  Vec3 n_in;
  bool quadric_entry = false;
  for (int i = 0; i < p.nplanes; ++i) {
    const Plane& pl = p.planes[i];
    const float dn = dot(pl.n, d), dist = pl.d - dot(pl.n, o);
    if (std::fabs(dn) < 1e-20f) {
      if (dist < 0) return false;
      continue;
    }
    const float t = dist / dn;
    if (dn < 0) {
      if (t > t_in) { t_in = t; n_in = pl.n; }
    } else if (t < t_out) {
      t_out = t;
    }
    if (t_in > t_out || t_out <= tmin) return false;
  }
  if (p.quadric != Quadric::None) {
    // Double precision: small quadrics seen from afar lose the discriminant in float.
    double ox = o.x, oy = o.y, oz = o.z, dx = d.x, dy = d.y, dz = d.z, a, b, c;
    if (p.quadric == Quadric::Ellipsoid) {
      ox /= p.radii.x; oy /= p.radii.y; oz /= p.radii.z;
      dx /= p.radii.x; dy /= p.radii.y; dz /= p.radii.z;
      a = dx * dx + dy * dy + dz * dz;
      b = ox * dx + oy * dy + oz * dz;
      c = ox * ox + oy * oy + oz * oz - 1.0;
    } else {
      const double rr = double(p.radii.x) * p.radii.x;
      a = dx * dx + dy * dy;
      b = ox * dx + oy * dy;
      c = ox * ox + oy * oy - rr;
    }
    if (a < 1e-30) {
      if (c > 0) return false;  // parallel to the cylinder axis, outside it
    } else {
      // Solve about the closest approach so the discriminant keeps its precision.
      const double tc = -b / a;
      const double cc = c + b * tc;  // value of the quadric at the closest point (times 1)
      const double disc = -cc / a;
      if (disc < 0) return false;
      const double s = std::sqrt(disc);
      const float t0 = float(tc - s), t1 = float(tc + s);
      if (t0 > t_in) { t_in = t0; quadric_entry = true; }
      t_out = std::min(t_out, t1);
    }
  }
  if (t_in > t_out || t_in <= tmin || t_in >= tmax) return false;
  if (quadric_entry) {
    const Vec3 q = o + d * t_in;
    if (p.quadric == Quadric::Ellipsoid)
      n_in = {q.x / (p.radii.x * p.radii.x), q.y / (p.radii.y * p.radii.y), q.z / (p.radii.z * p.radii.z)};
    else
      n_in = {q.x, q.y, 0};
  }
  hit.t = t_in;
  hit.n = normalize(p.dir_to_world(n_in));
  return true;
}

Scene::Scene(std::vector<Primitive> prims) : prims_(std::move(prims)) {
  if (prims_.empty()) return;
  nodes_.reserve(2 * prims_.size());
  nodes_.emplace_back();  // the root
  build(0, 0, int(prims_.size()), 0);
}

// Top-down SAH over primitive bounds, full sweep per axis (a few thousand primitives at
// most, so the O(n log^2 n) build is negligible next to rendering).
void Scene::build(int node, int first, int count, int depth) {
  Aabb box, cbox;
  std::vector<Aabb> pb(count);
  for (int i = 0; i < count; ++i) {
    pb[i] = prims_[first + i].world_bounds();
    box.grow(pb[i]);
    cbox.grow(pb[i].centre());
  }
  nodes_[node].box = box;
  nodes_[node].first = first;
  nodes_[node].count = count;
  if (count <= 2 || depth > 48) return;

  float best_cost = 1e30f;
  int best_axis = -1, best_split = 0;
  std::vector<int> order(count);
  std::vector<float> left_area(count);
  auto sort_along = [&](int axis) {
    std::iota(order.begin(), order.end(), 0);
    std::stable_sort(order.begin(), order.end(),
                     [&](int a, int b) { return pb[a].centre()[axis] < pb[b].centre()[axis]; });
  };
  for (int axis = 0; axis < 3; ++axis) {
    if (cbox.hi[axis] - cbox.lo[axis] <= 0) continue;
    sort_along(axis);
    Aabb acc;
    for (int i = 0; i < count; ++i) {
      acc.grow(pb[order[i]]);
      left_area[i] = acc.area();
    }
    acc = Aabb{};
    for (int i = count - 1; i > 0; --i) {
      acc.grow(pb[order[i]]);
      const float cost = left_area[i - 1] * float(i) + acc.area() * float(count - i);
      if (cost < best_cost) {
        best_cost = cost;
        best_axis = axis;
        best_split = i;
      }
    }
  }
  // Traversal step ~ one primitive test: keep a leaf when splitting does not pay.
  const float leaf_cost = box.area() * float(count);
  if (best_axis < 0 || best_cost + box.area() >= leaf_cost) return;

  sort_along(best_axis);
  std::vector<Primitive> sorted;
  sorted.reserve(count);
  for (int i : order) sorted.push_back(prims_[first + i]);
  std::copy(sorted.begin(), sorted.end(), prims_.begin() + first);

  const int left = int(nodes_.size());
  nodes_.emplace_back();
  nodes_.emplace_back();
  nodes_[node].first = left;
  nodes_[node].count = 0;
  build(left, first, best_split, depth + 1);
  build(left + 1, first + best_split, count - best_split, depth + 1);
}

// Slab test; returns the entry distance or +inf when the box is missed.
static inline float box_entry(const Aabb& b, Vec3 o, Vec3 inv_d, float tmin, float tmax) {
  float t0 = (b.lo.x - o.x) * inv_d.x, t1 = (b.hi.x - o.x) * inv_d.x;
  float lo = std::fmin(t0, t1), hi = std::fmax(t0, t1);
  t0 = (b.lo.y - o.y) * inv_d.y;
  t1 = (b.hi.y - o.y) * inv_d.y;
  lo = std::fmax(lo, std::fmin(t0, t1));
  hi = std::fmin(hi, std::fmax(t0, t1));
  t0 = (b.lo.z - o.z) * inv_d.z;
  t1 = (b.hi.z - o.z) * inv_d.z;
  lo = std::fmax(lo, std::fmin(t0, t1));
  hi = std::fmin(hi, std::fmax(t0, t1));
  lo = std::fmax(lo, tmin);
  hi = std::fmin(hi, tmax);
  return lo <= hi ? lo : 1e30f;
}

template <bool kAnyHit>
bool Scene::traverse(const Ray& r, float tmin, float tmax, Hit& hit, const std::uint8_t* skip_part) const {
  if (nodes_.empty()) return false;
  const Vec3 inv_d{1.0f / r.d.x, 1.0f / r.d.y, 1.0f / r.d.z};
  float best = tmax;
  bool found = false;
  int stack[64];
  int sp = 0;
  if (box_entry(nodes_[0].box, r.o, inv_d, tmin, best) >= 1e30f) return false;
  stack[sp++] = 0;
  while (sp > 0) {
    const BvhNode& n = nodes_[stack[--sp]];
    if (n.count > 0) {
      for (int i = n.first; i < n.first + n.count; ++i) {
        const Primitive& p = prims_[i];
        if (skip_part && p.part >= 0 && skip_part[p.part]) continue;
        Hit h;
        if (intersect_primitive(p, r, tmin, best, h)) {
          if (kAnyHit) return true;
          best = h.t;
          hit = h;
          hit.prim = i;
          found = true;
        }
      }
      continue;
    }
    const float ta = box_entry(nodes_[n.first].box, r.o, inv_d, tmin, best);
    const float tb = box_entry(nodes_[n.first + 1].box, r.o, inv_d, tmin, best);
    // Push the farther child first so the nearer one is visited first.
    if (ta <= tb) {
      if (tb < 1e30f) stack[sp++] = n.first + 1;
      if (ta < 1e30f) stack[sp++] = n.first;
    } else {
      if (ta < 1e30f) stack[sp++] = n.first;
      if (tb < 1e30f) stack[sp++] = n.first + 1;
    }
  }
  return found;
}

bool Scene::intersect(const Ray& r, float tmin, float tmax, Hit& hit, const std::uint8_t* skip_part) const {
  return traverse<false>(r, tmin, tmax, hit, skip_part);
}

bool Scene::occluded(const Ray& r, float tmin, float tmax, const std::uint8_t* skip_part) const {
  Hit unused;
  return traverse<true>(r, tmin, tmax, unused, skip_part);
}

}  // namespace splatpose::synth
