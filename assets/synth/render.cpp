#include "assets/synth/render.hpp"

#include <algorithm>
#include <cmath>

namespace splatpose::synth {
namespace {

// Lights are fixed in the world (not to the camera), so every view sees one consistent
// object: a warm key from above, a cooler fill from below-behind for the lower rings.
struct Light {
  Vec3 dir;  // towards the light
  Vec3 colour;
};
const Light kLights[2] = {{normalize(Vec3{0.5f, -0.55f, 0.67f}), {1.0f, 0.96f, 0.9f}},
                          {normalize(Vec3{-0.6f, 0.5f, -0.35f}), {0.42f, 0.45f, 0.52f}}};
constexpr float kAmbient = 0.14f;
constexpr float kShininess = 40.0f;
constexpr float kShadowEps = 2e-4f;
constexpr float kInf = 1e30f;

// Identity of what a sample sees; neighbouring pixels with different keys get supersampled.
std::uint32_t make_key(int id, bool masked, bool printed, int shadow_bits) {
  return (std::uint32_t(id + 1) << 4) | (masked ? 8u : 0u) | (printed ? 4u : 0u) | std::uint32_t(shadow_bits);
}

float lattice(int x, int y, int z, std::uint32_t seed) {
  std::uint32_t h = seed ^ (std::uint32_t(x) * 0x8da6b343u) ^ (std::uint32_t(y) * 0xd8163841u) ^ (std::uint32_t(z) * 0xcb1ab31fu);
  h ^= h >> 15;
  h *= 0x2c1b3c6du;
  h ^= h >> 12;
  h *= 0x297a2d39u;
  h ^= h >> 15;
  return float(h >> 8) * (1.0f / 16777216.0f);
}

// Smooth value noise in [0, 1] on the integer lattice.
float value_noise(Vec3 p, std::uint32_t seed) {
  const float fx = std::floor(p.x), fy = std::floor(p.y), fz = std::floor(p.z);
  const int x = int(fx), y = int(fy), z = int(fz);
  auto smooth = [](float t) { return t * t * (3 - 2 * t); };
  const float tx = smooth(p.x - fx), ty = smooth(p.y - fy), tz = smooth(p.z - fz);
  float v[2][2];
  for (int j = 0; j < 2; ++j)
    for (int k = 0; k < 2; ++k) {
      const float a = lattice(x, y + j, z + k, seed), b = lattice(x + 1, y + j, z + k, seed);
      v[j][k] = a + (b - a) * tx;
    }
  const float a = v[0][0] + (v[1][0] - v[0][0]) * ty, b = v[0][1] + (v[1][1] - v[0][1]) * ty;
  return a + (b - a) * tz;
}

struct Material {
  Vec3 albedo;
  float specular;
  bool printed;
};

// Surface colour at x: the primitive's albedo or print, times a solid mottling of the
// plastic. All fixed to the object, so every view sees the same surface.
Material material(const LegoObject& obj, const Primitive& p, Vec3 x, Vec3 n) {
  Material m{p.albedo, p.specular, false};
  if (p.print) {
    const Vec3 q = p.to_local(x), nl = p.dir_to_local(n);
    const float ax = std::fabs(nl.x), ay = std::fabs(nl.y), az = std::fabs(nl.z);
    float u, w;
    if (ax >= ay && ax >= az) u = q.y, w = q.z;
    else if (ay >= az) u = q.x, w = q.z;
    else u = q.x, w = q.y;
    u /= p.print_period;
    w /= p.print_period;
    bool on = false;
    if (p.print == 1) {
      const float du = u - std::floor(u) - 0.5f, dw = w - std::floor(w) - 0.5f;
      on = du * du + dw * dw < 0.09f;
    } else if (p.print == 2) {
      const float s = u + w;
      on = s - std::floor(s) < 0.35f;
    } else {
      on = ((int(std::floor(u)) + int(std::floor(w))) & 1) != 0;
    }
    if (on) m.albedo = p.print_colour, m.printed = true;
  }
  if (p.detail == Primitive::kHollowUnderside) {
    // Underside of a brick: dark hollow inside a rim, tubes between the stud positions.
    const Vec3 q = p.to_local(x), nl = p.dir_to_local(n);
    if (nl.z < -0.9f) {
      const float inv = 1.0f / obj.stud;
      const float u = (q.x - p.local_bounds.lo.x) * inv, w = (q.y - p.local_bounds.lo.y) * inv;
      const float su = (p.local_bounds.hi.x - p.local_bounds.lo.x) * inv, sw = (p.local_bounds.hi.y - p.local_bounds.lo.y) * inv;
      const float rim = 0.12f;
      bool solid = u < rim || w < rim || u > su - rim || w > sw - rim;
      if (!solid) {
        const float tu = std::round(u), tw = std::round(w);
        const float cu = su < 1.5f ? su * 0.5f : tu, cw = sw < 1.5f ? sw * 0.5f : tw;
        const float d2 = (u - cu) * (u - cu) + (w - cw) * (w - cw);
        const bool tube = (su < 1.5f || sw < 1.5f) ? d2 < 0.03f : (d2 < 0.11f && d2 > 0.06f);
        solid = tube && tu > 0.5f && tw > 0.5f && tu < su - 0.5f && tw < sw - 0.5f;
        if (su < 1.5f || sw < 1.5f) solid = d2 < 0.03f && (su < 1.5f ? (tw > 0.5f && tw < sw - 0.5f) : (tu > 0.5f && tu < su - 0.5f));
      }
      if (!solid) m.albedo = m.albedo * 0.3f, m.printed = !m.printed;
    }
  } else if (p.detail == Primitive::kStudLogo) {
    const Vec3 q = p.to_local(x), nl = p.dir_to_local(n);
    if (nl.z > 0.9f) {
      const float r = std::sqrt(q.x * q.x + q.y * q.y) / p.radii.x;
      if (r > 0.42f && r < 0.62f) m.albedo = m.albedo * 0.72f, m.printed = true;
    }
  }
  const float coarse = value_noise(x * (1.0f / (0.6f * obj.stud)), obj.texture_seed);
  const float fine = value_noise(x * (1.0f / (0.25f * obj.stud)), obj.texture_seed ^ 0x5bd1e995u);
  m.albedo = m.albedo * (1.0f + 0.2f * (coarse - 0.5f) + 0.12f * (fine - 0.5f));
  return m;
}

struct Sample {
  std::uint32_t good_key = 0, key = 0;  // key: the defective render's
  Vec3 good{1, 1, 1}, colour{1, 1, 1};  // linear
  bool masked = false;
};

// Primary rays of a pinhole camera: d(u, v) = base + u du + v dv in world axes.
class CameraRays {
 public:
  explicit CameraRays(const View& view) {
    const Eigen::Matrix3d rt = view.pose.R.transpose();
    const Eigen::Vector3d c = view.pose.center();
    origin_ = {float(c.x()), float(c.y()), float(c.z())};
    const Eigen::Vector3d du = rt.col(0) / view.K.fx, dv = rt.col(1) / view.K.fy;
    const Eigen::Vector3d base = rt.col(2) - du * view.K.cx - dv * view.K.cy;
    du_ = {float(du.x()), float(du.y()), float(du.z())};
    dv_ = {float(dv.x()), float(dv.y()), float(dv.z())};
    base_ = {float(base.x()), float(base.y()), float(base.z())};
  }
  Ray ray(double u, double v) const { return {origin_, normalize(base_ + du_ * float(u) + dv_ * float(v))}; }

 private:
  Vec3 origin_, du_, dv_, base_;
};

class Tracer {
 public:
  Tracer(const LegoObject& obj, const View& view, const Defect* defect) : obj_(obj), defect_(defect), camera_(view) {
    if (defect_ && defect_->type == "Missing" && !defect_->removed.empty()) removed_ = defect_->removed.data();
  }

  Ray ray(double u, double v) const { return camera_.ray(u, v); }

  Sample sample(double u, double v) const {
    const Ray r = ray(u, v);
    Sample s;
    Hit g;
    const bool hit = obj_.scene.intersect(r, 0.0f, kInf, g);
    int bits = 0;
    Material gm{};
    if (hit) {
      const Primitive& p = obj_.scene.prims()[g.prim];
      gm = material(obj_, p, r.o + r.d * g.t, g.n);
      s.good = shade(r, g, gm.albedo, gm.specular, nullptr, false, bits);
      s.good_key = make_key(g.prim, false, gm.printed, bits);
    }
    s.key = s.good_key;
    s.colour = s.good;
    if (!defect_) return s;

    const int nprims = int(obj_.scene.prims().size());
    if (removed_ && hit && removed_[obj_.scene.prims()[g.prim].part]) {
      Hit d;
      s.masked = true;
      if (obj_.scene.intersect(r, 0.0f, kInf, d, removed_)) {
        const Primitive& p = obj_.scene.prims()[d.prim];
        const Material m = material(obj_, p, r.o + r.d * d.t, d.n);
        s.colour = shade(r, d, m.albedo, m.specular, removed_, false, bits);
        s.key = make_key(d.prim, true, m.printed, bits);
      } else {
        s.colour = {1, 1, 1};
        s.key = make_key(-1, true, false, 0);
      }
    } else if (!defect_->burrs.empty()) {
      Hit b;
      int which = -1;
      float tmax = hit ? g.t : kInf;
      for (size_t i = 0; i < defect_->burrs.size(); ++i) {
        Hit h;
        if (intersect_primitive(defect_->burrs[i], r, 0.0f, tmax, h)) {
          b = h;
          tmax = h.t;
          which = int(i);
        }
      }
      if (which >= 0) {
        const Material m = material(obj_, defect_->burrs[which], r.o + r.d * b.t, b.n);
        s.masked = true;
        s.colour = shade(r, b, m.albedo, m.specular, nullptr, true, bits);
        s.key = make_key(nprims + which, true, false, bits);
      }
    } else if (!defect_->stains.empty() && hit) {
      const Vec3 x = r.o + r.d * g.t;
      for (const Stain& st : defect_->stains)
        if (stain_contains(st, x)) {
          s.masked = true;
          s.colour = shade(r, g, stain_albedo(st, gm.albedo), gm.specular * 0.5f, nullptr, false, bits);
          s.key = make_key(g.prim, true, gm.printed, bits);
          break;
        }
    }
    return s;
  }

 private:
  bool in_shadow(Vec3 p, Vec3 n, Vec3 l, const std::uint8_t* skip, bool with_burrs) const {
    const Ray sr{p + n * kShadowEps, l};
    if (obj_.scene.occluded(sr, 1e-6f, kInf, skip)) return true;
    if (with_burrs)
      for (const Primitive& b : defect_->burrs) {
        Hit h;
        if (intersect_primitive(b, sr, 1e-6f, kInf, h)) return true;
      }
    return false;
  }

  // Lambert + Blinn-Phong from two lights with hard shadows, hemispherical ambient.
  Vec3 shade(const Ray& r, const Hit& h, Vec3 albedo, float specular, const std::uint8_t* skip, bool with_burrs,
             int& bits) const {
    const Vec3 p = r.o + r.d * h.t;
    const Vec3 n = h.n, view = -r.d;
    Vec3 c = albedo * (kAmbient * (0.75f + 0.25f * n.z));
    bits = 0;
    for (int i = 0; i < 2; ++i) {
      const Light& L = kLights[i];
      const float ndl = dot(n, L.dir);
      if (ndl <= 0) continue;
      if (in_shadow(p, n, L.dir, skip, with_burrs)) {
        bits |= 1 << i;
        continue;
      }
      const Vec3 h2 = L.dir + view;
      const float hl = dot(h2, h2);
      const float spec = hl > 1e-12f ? specular * std::pow(std::max(0.0f, dot(n, h2) / std::sqrt(hl)), kShininess) : 0.0f;
      c += L.colour * (albedo * ndl + Vec3{spec, spec, spec});
    }
    return c;
  }

  const LegoObject& obj_;
  const Defect* defect_;
  CameraRays camera_;
  const std::uint8_t* removed_ = nullptr;
};

float noise_radius(const Stain& s, Vec3 dir) {
  float m = 1.0f;
  for (int i = 0; i < 3; ++i) m += s.wave_amp / 3.0f * std::sin(4.0f * dot(dir, s.wave_dir[i]) + s.wave_phase[i]);
  return s.radius * m;
}

}  // namespace

bool stain_contains(const Stain& s, Vec3 p) {
  const Vec3 v = p - s.centre;
  const float d2 = dot(v, v);
  const float rmax = s.radius * (1.0f + s.wave_amp);
  if (d2 > rmax * rmax) return false;
  if (d2 <= 0) return true;
  const float d = std::sqrt(d2);
  return d <= noise_radius(s, v * (1.0f / d));
}

Vec3 stain_albedo(const Stain& s, Vec3 albedo) {
  if (s.darken > 0) return albedo * (1.0f - s.darken);
  return albedo * (1.0f - s.opacity) + s.colour * s.opacity;
}

Ray camera_ray(const View& view, double u, double v) {
  return CameraRays(view).ray(u, v);
}

RenderOutput render_view(const LegoObject& object, const View& view, const Defect* defect, int supersample) {
  const int W = view.K.width, H = view.K.height;
  const bool has_defect = defect && defect->type != "good";
  const Tracer tracer(object, view, has_defect ? defect : nullptr);
  const int ss = std::max(1, supersample | 1);

  // Pass 1: one sample at each pixel centre.
  std::vector<Sample> base(size_t(W) * H);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) base[size_t(y) * W + x] = tracer.sample(x + 0.5, y + 0.5);

  RenderOutput out;
  out.rgb = Image(W, H, 3, 1.0f);
  if (has_defect) out.mask = Image(W, H, 1, 0.0f);
  auto differs = [&](int x, int y, bool good) {
    const Sample& c = base[size_t(y) * W + x];
    const int nb[4][2] = {{x - 1, y}, {x + 1, y}, {x, y - 1}, {x, y + 1}};
    for (const auto& q : nb) {
      if (q[0] < 0 || q[1] < 0 || q[0] >= W || q[1] >= H) continue;
      const Sample& o = base[size_t(q[1]) * W + q[0]];
      if (good ? o.good_key != c.good_key : o.key != c.key) return true;
    }
    return false;
  };

  // Pass 2: pixels on an identity edge get ss x ss samples (the centre one is reused).
  // The good colour uses the good render's decision; a defective pixel that has no masked
  // sample keeps the good colour, so it is bit-identical to the good render.
  std::vector<Sample> grid(size_t(ss) * ss);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const Sample& c = base[size_t(y) * W + x];
      const bool refine_good = ss > 1 && differs(x, y, true);
      const bool refine = has_defect ? (refine_good || (ss > 1 && differs(x, y, false))) : refine_good;
      if (refine)
        for (int j = 0; j < ss; ++j)
          for (int i = 0; i < ss; ++i)
            grid[size_t(j) * ss + i] = (2 * i + 1 == ss && 2 * j + 1 == ss)
                                           ? c
                                           : tracer.sample(x + (i + 0.5) / ss, y + (j + 0.5) / ss);
      Vec3 good = c.good;
      if (refine_good) {
        good = {0, 0, 0};
        for (const Sample& s : grid) good += s.good;
        good = good * (1.0f / float(grid.size()));
      }
      Vec3 colour = good;
      bool masked = false;
      if (has_defect) {
        if (refine) {
          Vec3 sum{0, 0, 0};
          for (const Sample& s : grid) {
            sum += s.colour;
            masked |= s.masked;
          }
          if (masked) colour = sum * (1.0f / float(grid.size()));
        } else if (c.masked) {
          masked = true;
          colour = c.colour;
        }
        if (masked) {
          out.mask.at(x, y, 0) = 1.0f;
          ++out.mask_pixels;
        }
      }
      for (int k = 0; k < 3; ++k) out.rgb.at(x, y, k) = linear_to_srgb(colour[k]);
    }
  return out;
}

std::vector<int> part_buffer(const LegoObject& object, const View& view) {
  const Tracer tracer(object, view, nullptr);
  std::vector<int> ids(size_t(view.K.width) * view.K.height, -1);
  for (int y = 0; y < view.K.height; ++y)
    for (int x = 0; x < view.K.width; ++x) {
      Hit h;
      if (object.scene.intersect(tracer.ray(x + 0.5, y + 0.5), 0.0f, kInf, h))
        ids[size_t(y) * view.K.width + x] = object.scene.prims()[h.prim].part;
    }
  return ids;
}

bool surface_at(const LegoObject& object, const View& view, double u, double v, SurfacePoint& out) {
  const Tracer tracer(object, view, nullptr);
  const Ray r = tracer.ray(u, v);
  Hit h;
  if (!object.scene.intersect(r, 0.0f, kInf, h)) return false;
  out.p = r.o + r.d * h.t;
  out.n = h.n;
  out.prim = h.prim;
  out.part = object.scene.prims()[h.prim].part;
  out.depth = h.t;
  return true;
}

}  // namespace splatpose::synth
