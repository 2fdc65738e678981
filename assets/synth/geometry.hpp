#pragma once
// Analytic convex primitives and a BVH over them: the ray caster under the synthetic
// objects. A primitive is the intersection of up to kMaxPlanes half-spaces and an optional
// quadric (ellipsoid or z-axis cylinder), expressed in its own frame. That covers bricks,
// plates, slopes (a box with one slanted plane), studs and round bricks (clipped
// cylinders), domes (a clipped sphere) and burrs (ellipsoids) with one intersection
// routine. Single precision: the objects live inside a unit sphere seen from 3-4 units.
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

namespace splatpose::synth {

struct Vec3 {
  float x = 0, y = 0, z = 0;
  Vec3() = default;
  constexpr Vec3(float x_, float y_, float z_) : x(x_), y(y_), z(z_) {}
  Vec3 operator+(Vec3 b) const { return {x + b.x, y + b.y, z + b.z}; }
  Vec3 operator-(Vec3 b) const { return {x - b.x, y - b.y, z - b.z}; }
  Vec3 operator*(float s) const { return {x * s, y * s, z * s}; }
  Vec3 operator*(Vec3 b) const { return {x * b.x, y * b.y, z * b.z}; }
  Vec3 operator/(Vec3 b) const { return {x / b.x, y / b.y, z / b.z}; }
  Vec3 operator-() const { return {-x, -y, -z}; }
  Vec3& operator+=(Vec3 b) { x += b.x; y += b.y; z += b.z; return *this; }
  float operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
  float& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
};
inline float dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
inline float length(Vec3 a) { return std::sqrt(dot(a, a)); }
inline Vec3 normalize(Vec3 a) { return a * (1.0f / length(a)); }
inline Vec3 vmin(Vec3 a, Vec3 b) { return {std::fmin(a.x, b.x), std::fmin(a.y, b.y), std::fmin(a.z, b.z)}; }
inline Vec3 vmax(Vec3 a, Vec3 b) { return {std::fmax(a.x, b.x), std::fmax(a.y, b.y), std::fmax(a.z, b.z)}; }

struct Ray {
  Vec3 o, d;  // d need not be unit length; t is measured in units of |d|
};

struct Aabb {
  Vec3 lo{1e30f, 1e30f, 1e30f}, hi{-1e30f, -1e30f, -1e30f};
  void grow(Vec3 p) { lo = vmin(lo, p); hi = vmax(hi, p); }
  void grow(const Aabb& b) { lo = vmin(lo, b.lo); hi = vmax(hi, b.hi); }
  Vec3 centre() const { return (lo + hi) * 0.5f; }
  float area() const {
    Vec3 e = hi - lo;
    return e.x < 0 ? 0.0f : 2.0f * (e.x * e.y + e.y * e.z + e.z * e.x);
  }
};

enum class Quadric : std::uint8_t { None, Ellipsoid, CylinderZ };

// Inside where dot(n, p) <= d (local frame).
struct Plane {
  Vec3 n;
  float d = 0;
};

constexpr int kMaxPlanes = 8;

struct Primitive {
  // Local frame: p_local = (dot(p - origin, axis[0]), dot(.., axis[1]), dot(.., axis[2])).
  Vec3 origin;
  std::array<Vec3, 3> axis{Vec3{1, 0, 0}, Vec3{0, 1, 0}, Vec3{0, 0, 1}};
  Quadric quadric = Quadric::None;
  Vec3 radii{1, 1, 1};  // ellipsoid semi-axes; cylinder uses radii.x
  std::array<Plane, kMaxPlanes> planes{};
  int nplanes = 0;
  Aabb local_bounds;    // bounds of the solid in its local frame (for the world AABB)

  int part = -1;        // owning part; -1 for defect geometry
  Vec3 albedo{0.5f, 0.5f, 0.5f};  // linear RGB
  float specular = 0.35f;
  // Printed decoration on the faces (toy prints), in the primitive's frame: 0 none,
  // 1 dots, 2 stripes, 3 checker; `print_period` in world units.
  std::uint8_t print = 0;
  float print_period = 0.1f;
  Vec3 print_colour;
  // Moulded detail drawn by shading: kHollowUnderside (tubes under a brick body, local
  // box from local_bounds), kStudLogo (embossed ring on a stud top).
  std::uint8_t detail = 0;
  static constexpr std::uint8_t kHollowUnderside = 1, kStudLogo = 2;

  void add_plane(Vec3 n, float d) { planes[nplanes++] = Plane{n, d}; }
  Aabb world_bounds() const;
  Vec3 to_local(Vec3 p) const { Vec3 q = p - origin; return {dot(q, axis[0]), dot(q, axis[1]), dot(q, axis[2])}; }
  Vec3 dir_to_local(Vec3 v) const { return {dot(v, axis[0]), dot(v, axis[1]), dot(v, axis[2])}; }
  Vec3 dir_to_world(Vec3 v) const { return axis[0] * v.x + axis[1] * v.y + axis[2] * v.z; }
};

// Builders in a local frame centred at `origin` with the given axes.
Primitive make_box(Vec3 lo, Vec3 hi);                           // local box [lo, hi]
Primitive make_cylinder_z(float radius, float z0, float z1);    // local x^2+y^2<=r^2, z in [z0,z1]
Primitive make_ellipsoid(Vec3 radii);                           // local, centred
// Rigid placement: local frame axes (orthonormal) and origin in world.
void place(Primitive& p, Vec3 origin, Vec3 ax, Vec3 ay, Vec3 az);

struct Hit {
  float t = 1e30f;
  int prim = -1;
  Vec3 n;  // unit world normal of the entered surface
};

// Entry intersection with one primitive for t in (tmin, tmax). A ray that starts inside
// the solid does not hit it (only entries count), which is what shadow rays leaving a
// surface want.
bool intersect_primitive(const Primitive& p, const Ray& r, float tmin, float tmax, Hit& hit);

struct BvhNode {
  Aabb box;
  int first = 0;  // leaf: first primitive; inner: index of the left child (right = left+1)
  int count = 0;  // > 0 for leaves
};

// Primitives are reordered at build time; `prims[i].part` keeps the part identity.
class Scene {
 public:
  Scene() = default;
  explicit Scene(std::vector<Primitive> prims);

  const std::vector<Primitive>& prims() const { return prims_; }
  const Aabb& bounds() const { return nodes_.empty() ? empty_ : nodes_[0].box; }

  // Nearest entry along the ray; parts flagged in `skip_part` (indexed by part, may be
  // null) are treated as absent.
  bool intersect(const Ray& r, float tmin, float tmax, Hit& hit, const std::uint8_t* skip_part = nullptr) const;
  bool occluded(const Ray& r, float tmin, float tmax, const std::uint8_t* skip_part = nullptr) const;

 private:
  template <bool kAnyHit>
  bool traverse(const Ray& r, float tmin, float tmax, Hit& hit, const std::uint8_t* skip_part) const;
  void build(int node, int first, int count, int depth);

  std::vector<Primitive> prims_;
  std::vector<BvhNode> nodes_;
  Aabb empty_;
};

}  // namespace splatpose::synth
