#include "assets/synth/object.hpp"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

#include "engine/core/error.hpp"
#include "engine/core/rng.hpp"

namespace splatpose::synth {
namespace {

// Grid units: one stud pitch = 1 (8 mm), one plate = 0.4 (3.2 mm), a brick is 3 plates.
constexpr float kPlate = 0.4f;
constexpr float kGap = 0.03f;   // seam inset per side: thin dark lines between bricks
constexpr float kGapZ = 0.03f;  // seam under each part
constexpr float kStudR = 0.3f, kStudH = 0.2f;

// Neutral accents besides the saturated palette.
enum Neutral : int { kBlack = -1, kWhite = -2, kGrey = -3, kLamp = -4, kTailLamp = -5 };

struct Cell {
  int x, y, z;
  auto operator<=>(const Cell&) const = default;
};

struct BuildPart {
  std::string kind;
  int colour = 0;
  std::vector<Primitive> prims;
  std::vector<int> codes;  // colour per primitive: palette index, or a Neutral code
  std::vector<char> is_stud;
  std::set<int> links;
  void add(const Primitive& p, int code, bool stud = false) {
    prims.push_back(p);
    codes.push_back(code);
    is_stud.push_back(stud);
  }
};

Vec3 rot_z(Vec3 v, float c, float s) { return {c * v.x - s * v.y, s * v.x + c * v.y, v.z}; }

// Orthonormal frame whose z axis is n.
void frame_from_normal(Vec3 n, Vec3& ax, Vec3& ay) {
  Vec3 helper = std::fabs(n.z) < 0.9f ? Vec3{0, 0, 1} : Vec3{1, 0, 0};
  ax = normalize(cross(helper, n));
  ay = cross(n, ax);
}

class Builder {
 public:
  explicit Builder(Rng& rng) : rng_(rng) {}

  std::vector<BuildPart> parts;
  std::map<Cell, int> cells;
  std::set<Cell> stud_tops;  // occupied cells whose top carries a stud

  int occupant(int x, int y, int z) const {
    auto it = cells.find({x, y, z});
    return it == cells.end() ? -1 : it->second;
  }
  bool is_free(int x, int y, int z, int sx, int sy, int h) const {
    for (int i = x; i < x + sx; ++i)
      for (int j = y; j < y + sy; ++j)
        for (int k = z; k < z + h; ++k)
          if (occupant(i, j, k) >= 0) return false;
    return true;
  }

  // Brick (h = 3), plate (h = 1) or tile (no studs). Returns the part or -1 when blocked.
  int box(const std::string& kind, int x, int y, int z, int sx, int sy, int h, int colour, bool studs) {
    if (!is_free(x, y, z, sx, sy, h)) return -1;
    BuildPart p{kind, colour, {}, {}, {}};
    p.add(make_box({x + kGap, y + kGap, z * kPlate + kGapZ}, {x + sx - kGap, y + sy - kGap, (z + h) * kPlate}), colour);
    std::vector<std::pair<int, int>> stud_cells;
    if (studs)
      for (int i = 0; i < sx; ++i)
        for (int j = 0; j < sy; ++j) stud_cells.push_back({x + i, y + j});
    return finish(std::move(p), x, y, z, sx, sy, h, stud_cells);
  }

  // Slope brick: `depth` cells along `facing` (0:+x 1:+y 2:-x 3:-y, the down-slope
  // direction), `width` across; a flat studded back row when depth > 1.
  int slope(int x, int y, int z, int depth, int width, int h, int facing, int colour) {
    const bool along_x = facing % 2 == 0;
    const int sx = along_x ? depth : width, sy = along_x ? width : depth;
    if (!is_free(x, y, z, sx, sy, h)) return -1;
    const float top = h * kPlate, low = h >= 3 ? kPlate : 0.08f;
    const float hd = depth * 0.5f, hw = width * 0.5f;
    Primitive b = make_box({-hd + kGap, -hw + kGap, kGapZ}, {hd - kGap, hw - kGap, top});
    const float x0 = depth > 1 ? -hd + 1.0f : -hd + kGap;  // start of the slanted face
    const float run = (hd - kGap) - x0;
    const float s = (top - low) / run;
    Vec3 n = normalize({s, 0, 1});
    b.add_plane(n, dot(n, Vec3{x0, 0, top}));
    const float ang = float(facing) * float(M_PI) * 0.5f, c = std::cos(ang), sn = std::sin(ang);
    const Vec3 origin{x + sx * 0.5f, y + sy * 0.5f, z * kPlate};
    const Vec3 ax = rot_z({1, 0, 0}, c, sn), ay = rot_z({0, 1, 0}, c, sn);
    place(b, origin, ax, ay, {0, 0, 1});
    BuildPart p{"slope", colour, {}, {}, {}};
    p.add(b, colour);
    std::vector<std::pair<int, int>> stud_cells;
    if (depth > 1)
      for (int j = 0; j < width; ++j) {
        Vec3 local{-hd + 0.5f, -hw + j + 0.5f, 0};
        Vec3 w = origin + ax * local.x + ay * local.y;
        stud_cells.push_back({int(std::floor(w.x)), int(std::floor(w.y))});
      }
    return finish(std::move(p), x, y, z, sx, sy, h, stud_cells);
  }

  // Round brick or plate, footprint size x size (1 or 2).
  int round(int x, int y, int z, int size, int h, int colour) {
    if (!is_free(x, y, z, size, size, h)) return -1;
    Primitive c = make_cylinder_z(size * 0.5f - kGap, kGapZ, h * kPlate);
    place(c, {x + size * 0.5f, y + size * 0.5f, z * kPlate}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1});
    BuildPart p{h >= 3 ? "round brick" : "round plate", colour, {}, {}, {}};
    p.add(c, colour);
    std::vector<std::pair<int, int>> stud_cells;
    for (int i = 0; i < size; ++i)
      for (int j = 0; j < size; ++j) stud_cells.push_back({x + i, y + j});
    return finish(std::move(p), x, y, z, size, size, h, stud_cells, size == 1);
  }

  // Dome: a clipped ellipsoid on a short collar.
  int dome(int x, int y, int z, int size, int colour) {
    const int h = size == 1 ? 2 : 3;
    if (!is_free(x, y, z, size, size, h)) return -1;
    const float r = size * 0.5f - kGap, collar = kPlate * 0.35f;
    const float rz = std::min(h * kPlate - collar, r * float(rng_.uniform(0.8, 1.1)));
    const Vec3 base{x + size * 0.5f, y + size * 0.5f, z * kPlate};
    Primitive ring = make_cylinder_z(r, kGapZ, collar);
    place(ring, base, {1, 0, 0}, {0, 1, 0}, {0, 0, 1});
    Primitive cap = make_ellipsoid({r, r, rz});
    cap.add_plane({0, 0, -1}, 0.0f);
    cap.local_bounds.lo.z = 0;
    place(cap, base + Vec3{0, 0, collar}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1});
    BuildPart p{"dome", colour, {}, {}, {}};
    p.add(ring, colour);
    p.add(cap, colour);
    return finish(std::move(p), x, y, z, size, size, h, {});
  }

  // Thin mast with a ball on top, on a 1x1 round base.
  int antenna(int x, int y, int z, int colour) {
    const int h = 5;
    if (!is_free(x, y, z, 1, 1, h)) return -1;
    const Vec3 base{x + 0.5f, y + 0.5f, z * kPlate};
    Primitive foot = make_cylinder_z(0.5f - kGap, kGapZ, kPlate);
    Primitive mast = make_cylinder_z(0.09f, kPlate, h * kPlate - 0.15f);
    Primitive ball = make_ellipsoid({0.17f, 0.17f, 0.17f});
    place(foot, base, {1, 0, 0}, {0, 1, 0}, {0, 0, 1});
    place(mast, base, {1, 0, 0}, {0, 1, 0}, {0, 0, 1});
    place(ball, base + Vec3{0, 0, h * kPlate - 0.17f}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1});
    BuildPart p{"antenna", colour, {}, {}, {}};
    p.add(foot, colour);
    p.add(mast, kGrey);
    p.add(ball, colour);
    return finish(std::move(p), x, y, z, 1, 1, h, {});
  }

  // Wheel with its axis along y, mounted on `host`; `side` -1 puts it on the -y side.
  int wheel(Vec3 centre, float radius, float width, int side, int hub_colour, int host) {
    const Vec3 ax{0, 0, 1}, ay{1, 0, 0}, az{0, float(side), 0};  // local z = outward axis
    Primitive tyre = make_cylinder_z(radius, 0, width);
    Primitive hub = make_cylinder_z(radius * 0.58f, 0, width + 0.06f);
    Primitive cap = make_cylinder_z(radius * 0.2f, 0, width + 0.12f);
    for (Primitive* p : {&tyre, &hub, &cap}) place(*p, centre, ax, ay, az);
    tyre.specular = 0.08f;
    BuildPart p{"wheel", kBlack, {}, {}, {}};
    p.add(tyre, kBlack);
    p.add(hub, hub_colour);
    p.add(cap, kGrey);
    // Keep the tyre's own volume clear (outside the body).
    const float y0 = side < 0 ? centre.y - width : centre.y, y1 = side < 0 ? centre.y : centre.y + width;
    Aabb keep;
    keep.grow({centre.x - radius, y0, centre.z - radius});
    keep.grow({centre.x + radius, y1, centre.z + radius});
    return mount(std::move(p), host, keep);
  }

  // Disc (eye, lamp, button) on a face: `at` on the face, `n` its outward normal.
  int disc(const std::string& kind, Vec3 at, Vec3 n, float radius, int colour, int pupil, int host) {
    Vec3 ax, ay;
    frame_from_normal(n, ax, ay);
    Primitive d = make_cylinder_z(radius, -0.02f, 0.09f);
    place(d, at, ax, ay, n);
    BuildPart p{kind, colour, {}, {}, {}};
    p.add(d, colour);
    if (pupil != 0) {
      Primitive q = make_cylinder_z(radius * 0.5f, 0.0f, 0.14f);
      place(q, at + ay * (radius * 0.15f), ax, ay, n);
      p.add(q, pupil);
    }
    // Keep the space in front of the disc clear.
    Aabb keep;
    for (Vec3 corner : {at - ax * radius - ay * radius, at + ax * radius + ay * radius})
      for (float depth : {0.0f, 0.6f}) keep.grow(corner + n * depth);
    return mount(std::move(p), host, keep);
  }

  // Fills the allowed cells of layer z with random bricks (h = 3), plates or tiles (h = 1).
  void tile(const std::set<std::pair<int, int>>& allowed, int z, int h, const std::string& kind,
            const std::vector<int>& colours, bool studs = true) {
    static const int kSizes[][2] = {{2, 4}, {4, 2}, {2, 3}, {3, 2}, {2, 2}, {1, 4}, {4, 1}, {1, 3},
                                    {3, 1}, {1, 2}, {2, 1}, {1, 6}, {6, 1}, {2, 6}, {6, 2}};
    for (auto [x, y] : allowed) {
      if (occupant(x, y, z) >= 0) continue;
      auto fits = [&](int sx, int sy) {
        for (int i = 0; i < sx; ++i)
          for (int j = 0; j < sy; ++j)
            if (!allowed.count({x + i, y + j})) return false;
        return is_free(x, y, z, sx, sy, h);
      };
      int sx = 1, sy = 1;
      for (int attempt = 0; attempt < 10; ++attempt) {
        const auto& s = kSizes[rng_.range(0, int(std::size(kSizes)) - 1)];
        if (fits(s[0], s[1])) {
          sx = s[0];
          sy = s[1];
          break;
        }
      }
      box(kind, x, y, z, sx, sy, h, colours[rng_.range(0, int(colours.size()) - 1)], studs);
    }
  }
  void tile_rect(int x0, int y0, int w, int d, int z, int h, const std::string& kind, const std::vector<int>& colours,
                 bool studs = true) {
    tile(rect(x0, y0, w, d), z, h, kind, colours, studs);
  }
  static std::set<std::pair<int, int>> rect(int x0, int y0, int w, int d) {
    std::set<std::pair<int, int>> s;
    for (int i = 0; i < w; ++i)
      for (int j = 0; j < d; ++j) s.insert({x0 + i, y0 + j});
    return s;
  }

  // Top z (exclusive) of the column at (x, y), or `none` when empty.
  int column_top(int x, int y, int none = -1) const {
    int top = none;
    for (const auto& [c, id] : cells)
      if (c.x == x && c.y == y) top = std::max(top, c.z + 1);
    return top;
  }

 private:
  int finish(BuildPart p, int x, int y, int z, int sx, int sy, int h, const std::vector<std::pair<int, int>>& stud_cells,
             bool single_centre_stud = false) {
    const int id = int(parts.size());
    for (int i = x; i < x + sx; ++i)
      for (int j = y; j < y + sy; ++j) {
        for (int k = z; k < z + h; ++k) cells[{i, j, k}] = id;
        for (int k : {z - 1, z + h}) {
          int other = occupant(i, j, k);
          if (other >= 0 && other != id) {
            p.links.insert(other);
            parts[other].links.insert(id);
          }
        }
      }
    const float top = (z + h) * kPlate;
    for (auto [i, j] : stud_cells) {
      stud_tops.insert({i, j, z + h - 1});
      Primitive s = make_cylinder_z(single_centre_stud ? kStudR * 0.9f : kStudR, -0.01f, kStudH);
      place(s, {i + 0.5f, j + 0.5f, top}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1});
      p.add(s, p.colour, true);
    }
    parts.push_back(std::move(p));
    return id;
  }

  // A part off the grid: the free cells whose centres lie in `keep` are reserved for it so
  // later parts keep clear of it.
  int mount(BuildPart p, int host, const Aabb& keep) {
    const int id = int(parts.size());
    if (host >= 0) {
      p.links.insert(host);
      parts[host].links.insert(id);
    }
    for (int i = int(std::floor(keep.lo.x)); i <= int(std::floor(keep.hi.x)); ++i)
      for (int j = int(std::floor(keep.lo.y)); j <= int(std::floor(keep.hi.y)); ++j)
        for (int k = int(std::floor(keep.lo.z / kPlate)); k <= int(std::floor(keep.hi.z / kPlate)); ++k) {
          const Vec3 m{i + 0.5f, j + 0.5f, (k + 0.5f) * kPlate};
          const bool inside = m.x >= keep.lo.x && m.x <= keep.hi.x && m.y >= keep.lo.y && m.y <= keep.hi.y &&
                              m.z >= keep.lo.z && m.z <= keep.hi.z;
          if (inside && occupant(i, j, k) < 0) cells[{i, j, k}] = id;
        }
    parts.push_back(std::move(p));
    return id;
  }

  Rng& rng_;
};

// ---------------------------------------------------------------------------------------
// Shapes. Every builder faces +x, stands on z = 0 and uses palette roles 0..5
// (role r -> palette colour r % k), so all of the object's colours appear.

struct Roles {
  int k;
  int operator()(int role) const { return role % k; }
};

void build_animal(Builder& b, Rng& rng, Roles c) {
  const int L = rng.range(4, 7), W = rng.range(2, 4), leg_bricks = rng.range(1, 2), body_layers = rng.range(1, 2);
  const int body = c(0), legs = rng.chance(0.5) ? c(0) : c(1), accent = c(2);
  // Paws pointing forward, legs at the corners.
  for (int y : {0, W - 1}) {
    b.box("plate", 0, y, 0, 2, 1, 1, c(1), true);
    b.box("plate", L - 1, y, 0, 2, 1, 1, c(1), true);
    for (int k = 0; k < leg_bricks; ++k) {
      b.box("brick", 0, y, 1 + 3 * k, 1, 1, 3, legs, true);
      b.box("brick", L - 1, y, 1 + 3 * k, 1, 1, 3, legs, true);
    }
  }
  const int zb = 1 + 3 * leg_bricks;
  b.tile_rect(0, 0, L, W, zb, 1, "plate", {c(3), body});
  for (int i = 0; i < body_layers; ++i) b.tile_rect(0, 0, L, W, zb + 1 + 3 * i, 3, "brick", {body, body, c(4)});
  const int zt = zb + 1 + 3 * body_layers;
  // Neck, then a head that overhangs the chest.
  const int hx = rng.range(2, 3), hw = std::min(W, rng.range(2, 3)), yh = (W - hw) / 2;
  const int head_layers = rng.range(1, 2);
  b.tile_rect(L - 2, yh, 2, hw, zt, 3, "brick", {body});
  for (int i = 0; i < head_layers; ++i) b.tile_rect(L - 2, yh, hx + 1, hw, zt + 3 + 3 * i, 3, "brick", {c(5), body});
  const int zh = zt + 3 + 3 * head_layers;
  const int head_front = b.occupant(L - 1 + hx, yh, zh - 1);
  const float fx = float(L - 1 + hx) - kGap;
  for (float ey : {yh + 0.5f, yh + hw - 0.5f})
    b.disc("eye", {fx, ey, zh * kPlate - 0.5f}, {1, 0, 0}, 0.28f, kWhite, kBlack, head_front);
  b.disc("nose", {fx, yh + hw * 0.5f, (zh - 3 * head_layers) * kPlate + 0.35f}, {1, 0, 0}, 0.22f, kBlack, 0, head_front);
  // Ears.
  for (int ey : {yh, yh + hw - 1}) {
    if (rng.chance(0.5))
      b.slope(L - 2, ey, zh, 1, 1, 2, 2, accent);
    else
      b.dome(L - 2, ey, zh, 1, accent);
  }
  // Tail over the back.
  b.box("plate", -2, W / 2, zt, 3, 1, 1, accent, true);
  if (rng.chance(0.6)) b.round(-2, W / 2, zt + 1, 1, 3, c(1));
  // Spots and a ridge on the back.
  for (int i = 0, spots = rng.range(1, 4); i < spots; ++i) {
    int x = rng.range(0, L - 3), y = rng.range(0, W - 1);
    if (b.column_top(x, y) == zt) b.box("plate", x, y, zt, 1, rng.range(1, 2), 1, accent, true);
  }
}

void build_vehicle(Builder& b, Rng& rng, Roles c) {
  const int L = rng.range(6, 10), W = rng.range(4, 6);
  const int hood = rng.range(2, 3), cab = rng.range(2, 3);
  const float R = float(rng.uniform(0.95, 1.2));
  std::vector<int> axle_x = {1, L - 2};
  if (L >= 9 && rng.chance(0.5)) axle_x.insert(axle_x.begin() + 1, L / 2);
  for (int x : axle_x) {
    int axle = b.box("brick", x, 0, 0, 1, W, 3, c(4), false);
    for (int side : {-1, 1}) {
      const float y = side < 0 ? -0.05f : W + 0.05f;
      b.wheel({x + 0.5f, y, 0.6f}, R, 0.85f, side, c(5), axle);
    }
  }
  b.tile_rect(0, 0, L, W, 3, 1, "plate", {c(1)});
  if (rng.chance(0.5)) b.tile_rect(0, 0, L, W, 4, 1, "plate", {c(1), c(0)});
  const int z = b.column_top(0, 0);
  // Hood with a sloped front.
  b.tile_rect(L - hood, 0, hood, W, z, 3, "brick", {c(0)});
  for (int y = 0; y < W;) {
    int w = std::min(W - y, rng.range(1, 2));
    b.slope(L - 2, y, z + 3, 2, w, 3, 0, c(0));
    y += w;
  }
  if (hood == 3) b.tile_rect(L - 3, 0, 1, W, z + 3, 1, "tile", {c(2)}, false);
  // Lamps on the front face.
  const int front = b.occupant(L - 1, 0, z);
  for (float y : {0.6f, W - 0.6f}) b.disc("lamp", {L - kGap, y, (z + 1.5f) * kPlate}, {1, 0, 0}, 0.25f, kLamp, 0, front);
  // Cabin with a windscreen slope and a roof.
  const int cab_x = L - hood - cab, cab_layers = rng.range(2, 3);
  for (int i = 0; i < cab_layers; ++i) b.tile_rect(cab_x, 0, cab, W, z + 3 * i, 3, "brick", {c(2), c(0)});
  const int zr = z + 3 * cab_layers;
  for (int y = 0; y < W;) {
    int w = std::min(W - y, rng.range(1, 3));
    b.slope(cab_x + cab - 2, y, zr, 2, w, 3, 0, c(3));
    y += w;
  }
  if (cab == 3) b.tile_rect(cab_x, 0, 1, W, zr, 1, "plate", {c(0)});
  if (rng.chance(0.5)) b.antenna(cab_x, 0, b.column_top(cab_x, 0), c(4));
  // Rear: bed walls, cargo or a spoiler.
  const int rear = cab_x;
  const int style = rng.range(0, 2);
  if (style == 0) {
    std::set<std::pair<int, int>> wall;
    for (int x = 0; x < rear; ++x) wall.insert({x, 0}), wall.insert({x, W - 1});
    for (int y = 0; y < W; ++y) wall.insert({0, y});
    b.tile(wall, z, 3, "brick", {c(0), c(3)});
    for (int i = 0, crates = rng.range(0, 2); i < crates; ++i) b.box("brick", rng.range(1, std::max(1, rear - 2)), 1, z, 2, 2, 3, c(5), true);
  } else if (style == 1) {
    b.tile_rect(0, 0, rear, W, z, 3, "brick", {c(3), c(4)});
    if (rear >= 2) b.tile_rect(0, 0, rear, W, z + 3, 3, "brick", {c(3), c(4)});
  } else {
    b.round(0, 0, z, 1, 3, c(5));
    b.round(0, W - 1, z, 1, 3, c(5));
    b.tile_rect(0, 0, 2, W, z + 3, 1, "plate", {c(2)});
  }
  const int back = b.occupant(0, 0, z);
  if (back >= 0)
    for (float y : {0.6f, W - 0.6f}) b.disc("lamp", {kGap, y, (z + 1.5f) * kPlate}, {-1, 0, 0}, 0.22f, kTailLamp, 0, back);
}

void build_robot(Builder& b, Rng& rng, Roles c) {
  // Chunky proportions: a thin robot is small in the frame once scaled into the sphere.
  const int W = rng.range(4, 5), D = rng.range(2, 3), lw = rng.chance(0.7) ? 2 : 1;
  const int leg_bricks = rng.range(1, 2), torso_layers = 2, arm_bricks = rng.range(1, 2);
  for (int y : {0, W - lw}) {
    b.box("plate", 0, y, 0, D + 1, lw, 1, c(3), true);
    for (int k = 0; k < leg_bricks; ++k) b.box("brick", 0, y, 1 + 3 * k, D, lw, 3, k % 2 ? c(1) : c(4), true);
  }
  const int zh = 1 + 3 * leg_bricks;
  b.tile_rect(0, 0, D, W, zh, 1, "plate", {c(3)});
  for (int i = 0; i < torso_layers; ++i) b.tile_rect(0, 0, D, W, zh + 1 + 3 * i, 3, "brick", {c(0), c(0), c(2)});
  const int zs = zh + 1 + 3 * torso_layers;
  b.tile_rect(0, -1, D, W + 2, zs, 1, "plate", {c(1)});
  // Arms hang under the shoulder overhang.
  for (int y : {-1, W}) {
    for (int k = 1; k <= arm_bricks; ++k) b.box("brick", 0, y, zs - 3 * k, 2, 1, 3, k % 2 ? c(2) : c(5), true);
    b.round(1, y, zs - 3 * arm_bricks - 1, 1, 1, c(4));
  }
  // Chest buttons.
  const int chest = b.occupant(D - 1, W / 2, zh + 2);
  for (int i = 0, buttons = rng.range(1, 3); i < buttons; ++i)
    b.disc("button", {D - kGap, W * 0.5f + (i - 1) * 0.8f, (zh + 2.5f) * kPlate}, {1, 0, 0}, 0.2f, c(3 + i), 0, chest);
  // Neck and head, flush with the chest.
  const int yn = W / 2 - 1, xh = D - 2;
  b.box("plate", xh, yn, zs + 1, 2, 2, 1, c(4), true);
  const int head_style = rng.range(0, 2);
  int head = head_style == 1 ? b.round(xh, yn, zs + 2, 2, 3, c(5)) : b.box("brick", xh, yn, zs + 2, 2, 2, 3, c(5), true);
  if (head_style == 2) b.box("brick", xh, yn, zs + 5, 2, 2, 3, c(5), true);
  const int zt = b.column_top(xh, yn);
  for (float y : {yn + 0.55f, yn + 1.45f})
    b.disc("eye", {xh + 2 - kGap - (head_style == 1 ? 0.14f : 0.0f), y, (zs + 3.6f) * kPlate}, {1, 0, 0}, 0.22f,
           kWhite, kBlack, head);
  if (rng.chance(0.5))
    b.dome(xh, yn, zt, 2, c(2));
  else
    b.antenna(xh + rng.range(0, 1), yn + rng.range(0, 1), zt, c(3));
}

void build_building(Builder& b, Rng& rng, Roles c) {
  const int X = rng.range(5, 7), Y = rng.range(4, 6), layers = rng.range(2, 3);
  b.box("plate", -1, -1, 0, X + 2, Y + 2, 1, c(3), true);  // one base plate holds it all
  std::set<std::pair<int, int>> ring;
  for (int x = 0; x < X; ++x) ring.insert({x, 0}), ring.insert({x, Y - 1});
  for (int y = 0; y < Y; ++y) ring.insert({0, y}), ring.insert({X - 1, y});
  const int door = rng.range(1, Y - 3);
  for (int i = 0; i < layers; ++i) {
    auto cells = ring;
    if (i < 2) cells.erase({X - 1, door}), cells.erase({X - 1, door + 1});     // door
    if (i == 1)
      for (int x = 1; x + 1 < X; x += 3) cells.erase({x, 0}), cells.erase({x, Y - 1});  // windows
    b.tile(cells, 1 + 3 * i, 3, "brick", {c(0), c(0), c(1)});
  }
  const int zr = 1 + 3 * layers;
  b.tile_rect(0, 0, X, Y, zr, 1, "plate", {c(2)});
  // Pitched roof: slopes down toward -y and +y, a ridge between.
  for (int x = 0; x < X;) {
    int w = std::min(X - x, rng.range(1, 3));
    b.slope(x, 0, zr + 1, 2, w, 3, 3, c(4));
    b.slope(x, Y - 2, zr + 1, 2, w, 3, 1, c(4));
    x += w;
  }
  if (Y > 4) b.tile_rect(0, 2, X, Y - 4, zr + 1, 3, "brick", {c(4)});
  const int cx = rng.range(0, X - 1), cy = rng.chance(0.5) ? 0 : Y - 1;
  const int zc = b.column_top(cx, cy);
  b.box("brick", cx, cy, zc, 1, 1, 3, c(1), true);
  // Garden: a tree or flowers on the base plate.
  if (rng.chance(0.6)) {
    const int ty = rng.chance(0.5) ? -1 : Y;
    b.round(-1, ty, 1, 1, 3, c(5));
    b.round(-1, ty, 4, 1, 3, c(5));
  }
  for (int i = 0, flowers = rng.range(1, 3); i < flowers; ++i) {
    const int fy = rng.range(0, Y - 1);
    b.round(X, fy, 1, 1, 1, c(5));
    b.dome(X, fy, 2, 1, c(1 + i));
  }
  const int front = b.occupant(X - 1, 0, 2);
  if (front >= 0) b.disc("lamp", {X - kGap, 0.5f, 2.5f * kPlate}, {1, 0, 0}, 0.2f, kLamp, 0, front);
}

void build_sculpture(Builder& b, Rng& rng, Roles c) {
  // A compact stepped block with a few turrets.
  const int X = rng.range(4, 6), Y = rng.range(4, 6);
  b.box("plate", 0, 0, 0, X, Y, 1, c(0), true);
  int x0 = 0, y0 = 0, x1 = X, y1 = Y, z = 1;
  for (int level = 0, levels = rng.range(2, 4); level < levels && x1 - x0 >= 2 && y1 - y0 >= 2; ++level) {
    b.tile_rect(x0, y0, x1 - x0, y1 - y0, z, 3, "brick", {c(1 + level), c(2 + level), c(3 + level)});
    z += 3;
    if (rng.chance(0.5)) x0 += 1; else x1 -= 1;
    if (rng.chance(0.5)) y0 += 1; else y1 -= 1;
  }
  for (int i = 0, turrets = rng.range(2, 4); i < turrets; ++i) {
    const int x = rng.range(0, X - 1), y = rng.range(0, Y - 1);
    for (int k = 0, height = rng.range(1, 2); k < height; ++k) {
      if (b.round(x, y, b.column_top(x, y, 1), 1, 3, c(4 + i)) < 0) break;
    }
  }
}

// Extra parts on free studs, so shapes vary beyond their templates and reach a part count.
void decorate(Builder& b, Rng& rng, Roles c, int target) {
  std::vector<Cell> tops(b.stud_tops.begin(), b.stud_tops.end());
  // No higher than one plate above the template: compact objects fill more of the frame
  // (a tower scaled into the unit sphere is thin), and the frame is what SfM gets to see.
  int top = 0;
  for (const auto& [cell, id] : b.cells) top = std::max(top, cell.z);
  for (int attempt = 0; attempt < 600 && int(b.parts.size()) < target && !tops.empty(); ++attempt) {
    const Cell t = tops[rng.range(0, int(tops.size()) - 1)];
    const int x = t.x, y = t.y, z = t.z + 1;
    if (b.occupant(x, y, z) >= 0 || z > top + 1) continue;
    const int colour = c(rng.range(0, 5));
    const int kind = rng.range(0, 9);
    int id = -1;
    switch (kind) {
      case 0: case 1: id = b.box("plate", x, y, z, 1, rng.range(1, 2), 1, colour, true); break;
      case 2: id = b.box("plate", x, y, z, rng.range(1, 2), 1, 1, colour, true); break;
      case 3: id = b.box("tile", x, y, z, 1, rng.range(1, 2), 1, colour, false); break;
      case 4: id = b.round(x, y, z, 1, rng.chance(0.5) ? 1 : 3, colour); break;
      case 5: id = b.dome(x, y, z, 1, colour); break;
      case 6: id = b.slope(x, y, z, 1, 1, 2, rng.range(0, 3), colour); break;
      case 7: {  // 2x1 slope whose studded back row sits on (x, y)
        const int f = rng.range(0, 3);
        id = b.slope(x - (f == 2 ? 1 : 0), y - (f == 3 ? 1 : 0), z, 2, 1, 3, f, colour);
        break;
      }
      case 8: id = b.box("brick", x, y, z, 1, rng.range(1, 2), 3, colour, true); break;
      default: id = b.round(x, y, z, 1, 1, colour); break;
    }
    // Every variant covers (x, y), so it sits on the stud it was drawn for.
    if (id >= 0) {
      for (const Cell& s : b.stud_tops)
        if (b.occupant(s.x, s.y, s.z) == id) tops.push_back(s);
    }
  }
}

struct Rgb8 {
  int r, g, b;
};
// Saturated LEGO-like colours (sRGB).
constexpr Rgb8 kPalette[] = {{201, 26, 9},   {0, 85, 191},   {245, 205, 47}, {35, 120, 65},  {254, 138, 24},
                             {75, 159, 74},  {54, 174, 191}, {160, 60, 140}, {90, 147, 219}, {187, 233, 11},
                             {255, 105, 143}, {120, 60, 190}};

Vec3 rgb_linear(Rgb8 c) { return {srgb_to_linear(c.r / 255.0f), srgb_to_linear(c.g / 255.0f), srgb_to_linear(c.b / 255.0f)}; }

Vec3 neutral_colour(int code) {
  switch (code) {
    case kBlack: return rgb_linear({27, 27, 30});
    case kWhite: return rgb_linear({242, 243, 242});
    case kGrey: return rgb_linear({160, 165, 169});
    case kLamp: return rgb_linear({255, 236, 140});
    default: return rgb_linear({230, 40, 30});
  }
}

}  // namespace

float srgb_to_linear(float v) { return v <= 0.04045f ? v / 12.92f : std::pow((v + 0.055f) / 1.055f, 2.4f); }
float linear_to_srgb(float v) {
  v = std::clamp(v, 0.0f, 1.0f);
  return v <= 0.0031308f ? v * 12.92f : 1.055f * std::pow(v, 1.0f / 2.4f) - 0.055f;
}

const std::vector<std::string>& shape_names() {
  static const std::vector<std::string> names = {"animal", "vehicle", "robot", "building", "sculpture"};
  return names;
}

LegoObject build_object(std::uint64_t seed, const std::string& shape_in) {
  const auto& names = shape_names();
  Rng rng = Rng::stream(stream_key({seed, 0x0b1ec7}));
  std::string shape = shape_in;
  if (shape.empty()) shape = names[rng.range(0, int(names.size()) - 1)];
  if (std::find(names.begin(), names.end(), shape) == names.end()) {
    std::string list;
    for (const auto& n : names) list += (list.empty() ? "" : ", ") + n;
    throw Error("unknown shape '" + shape + "' (known: " + list + ")");
  }

  LegoObject obj;
  obj.shape = shape;
  // 3-6 saturated colours, far enough apart that neighbouring parts stand out.
  std::vector<int> pool(std::size(kPalette));
  for (int i = 0; i < int(pool.size()); ++i) pool[i] = i;
  for (int i = int(pool.size()) - 1; i > 0; --i) std::swap(pool[i], pool[rng.range(0, i)]);
  const int want = rng.range(3, 6);
  for (float min_dist : {0.45f, 0.3f, 0.0f})
    for (int i : pool) {
      if (int(obj.palette.size()) >= want) break;
      const Vec3 c = rgb_linear(kPalette[i]);
      bool ok = true;
      for (Vec3 o : obj.palette) {
        Vec3 d{linear_to_srgb(c.x) - linear_to_srgb(o.x), linear_to_srgb(c.y) - linear_to_srgb(o.y),
               linear_to_srgb(c.z) - linear_to_srgb(o.z)};
        ok = ok && length(d) >= min_dist && length(d) > 1e-3f;
      }
      if (ok) obj.palette.push_back(c);
    }
  const int k = int(obj.palette.size());
  Roles roles{k};

  Builder b(rng);
  if (shape == "animal") build_animal(b, rng, roles);
  else if (shape == "vehicle") build_vehicle(b, rng, roles);
  else if (shape == "robot") build_robot(b, rng, roles);
  else if (shape == "building") build_building(b, rng, roles);
  else build_sculpture(b, rng, roles);
  const int core = int(b.parts.size());
  const int low = std::max(core + 6, 32);
  const int target = std::clamp(rng.range(low, low + 30), 20, 80);
  decorate(b, rng, roles, target);
  std::vector<Primitive> prims;
  for (size_t i = 0; i < b.parts.size(); ++i) {
    Part p;
    p.kind = b.parts[i].kind;
    p.colour = b.parts[i].colour;
    p.links.assign(b.parts[i].links.begin(), b.parts[i].links.end());
    // Most bricks carry a print (dots, stripes, checks): toys have them, and they give SfM
    // and the CNN texture on otherwise flat faces.
    const bool flat_body = p.kind == "brick" || p.kind == "plate" || p.kind == "tile" || p.kind == "slope";
    const bool printed = flat_body && p.colour >= 0 && rng.chance(0.9);
    const int print_kind = rng.range(1, 3);
    // Mostly two-tone prints (quiet, so stains stand out); some in the contrasting colour
    // (palette, white or black) that differs most in luma from the part.
    const bool contrast_print = rng.chance(0.25);
    int print_code = kWhite;
    if (printed && contrast_print) {
      auto luma = [&](int code) {
        const Vec3 c = code >= 0 ? obj.palette[code] : neutral_colour(code);
        return 0.299f * linear_to_srgb(c.x) + 0.587f * linear_to_srgb(c.y) + 0.114f * linear_to_srgb(c.z);
      };
      std::vector<std::pair<float, int>> options;
      for (int code = -2; code < k; ++code)
        if (code != p.colour) options.push_back({-std::fabs(luma(code) - luma(p.colour)), code});
      std::sort(options.begin(), options.end());
      print_code = options[std::min<size_t>(options.size() - 1, rng.range(0, 1))].second;
    }
    // Pattern period of 0.28-0.5 stud: blobs of a few pixels at 400 px, where SIFT finds
    // them (measured: prints give SIFT most of its keypoints, the mottling next to none).
    const float period = float(rng.uniform(0.28, 0.5));
    for (size_t j = 0; j < b.parts[i].prims.size(); ++j) {
      Primitive q = b.parts[i].prims[j];
      const int code = b.parts[i].codes[j];
      q.albedo = code >= 0 ? obj.palette[code % k] : neutral_colour(code);
      q.part = int(i);
      if (flat_body && j == 0 && q.quadric == Quadric::None) q.detail = Primitive::kHollowUnderside;
      if (j > 0 && q.quadric == Quadric::CylinderZ && b.parts[i].is_stud[j]) q.detail = Primitive::kStudLogo;
      if (printed && j == 0) {
        q.print = std::uint8_t(print_kind);
        q.print_period = period;
        if (contrast_print) {
          q.print_colour = print_code >= 0 ? obj.palette[print_code % k] : neutral_colour(print_code);
        } else {
          // Two-tone: a darker shade of a light plastic, a lighter one of a dark plastic.
          const float l = 0.2126f * q.albedo.x + 0.7152f * q.albedo.y + 0.0722f * q.albedo.z;
          q.print_colour = l > 0.2f ? q.albedo * 0.3f : q.albedo * 0.7f + Vec3{0.3f, 0.3f, 0.3f};
        }
      }
      prims.push_back(q);
    }
    obj.parts.push_back(std::move(p));
  }

  // A part is removable when taking it away splits nothing off (no part is left hanging
  // in the air that was held by it).
  const int n = int(obj.parts.size());
  auto components_without = [&](int removed) {
    std::vector<char> seen(n, 0);
    int comps = 0;
    for (int s = 0; s < n; ++s) {
      if (s == removed || seen[s]) continue;
      ++comps;
      std::vector<int> stack = {s};
      seen[s] = 1;
      while (!stack.empty()) {
        int u = stack.back();
        stack.pop_back();
        for (int v : obj.parts[u].links)
          if (v != removed && !seen[v]) seen[v] = 1, stack.push_back(v);
      }
    }
    return comps;
  };
  const int full = components_without(-1);
  for (int i = 0; i < n; ++i)
    obj.parts[i].removable = components_without(i) == full - (obj.parts[i].links.empty() ? 1 : 0);

  // Centre on the origin, scale into the unit sphere, turn to a random heading.
  Aabb box;
  for (const Primitive& q : prims) box.grow(q.world_bounds());
  const Vec3 centre = box.centre();
  float radius = 0;
  for (const Primitive& q : prims) {
    const Aabb wb = q.world_bounds();
    for (int i = 0; i < 8; ++i) {
      Vec3 corner{(i & 1) ? wb.hi.x : wb.lo.x, (i & 2) ? wb.hi.y : wb.lo.y, (i & 4) ? wb.hi.z : wb.lo.z};
      radius = std::max(radius, length(corner - centre));
    }
  }
  const float scale = 1.0f / radius;
  const float yaw = float(rng.uniform(0, 2 * M_PI)), cy = std::cos(yaw), sy = std::sin(yaw);
  for (Primitive& q : prims) {
    q.origin = rot_z((q.origin - centre) * scale, cy, sy);
    for (Vec3& a : q.axis) a = rot_z(a, cy, sy);
    for (int i = 0; i < q.nplanes; ++i) q.planes[i].d *= scale;
    q.radii = q.radii * scale;
    q.print_period *= scale;
    q.local_bounds.lo = q.local_bounds.lo * scale;
    q.local_bounds.hi = q.local_bounds.hi * scale;
  }
  obj.stud = scale;
  obj.texture_seed = std::uint32_t(rng.next());
  obj.scene = Scene(std::move(prims));
  // Rig radius 3, 3.5 or 4 as in MAD-Sim; the nearer ones more often, as the object
  // must keep enough pixels for SfM at the smaller preset sizes.
  const double pick = rng.uniform();
  obj.rig_radius = pick < 0.5 ? 3.0 : (pick < 0.8 ? 3.5 : 4.0);
  return obj;
}

}  // namespace splatpose::synth
