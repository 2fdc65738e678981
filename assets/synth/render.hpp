#pragma once
// CPU ray caster for the synthetic objects: shading, defects and their exact masks.
//
// A defective view is rendered together with the good view at the same pose, sample by
// sample. A sample is "masked" when the defect changes what it sees (another primitive,
// a burr, a stain); masked samples are shaded in the defective world, all others exactly
// as in the good render (lighting of good surfaces ignores the defect). A pixel is in the
// mask iff one of its samples is masked, and every other pixel is bit-identical to the
// good render; so the mask is the set of pixels where the two renders differ, decided by
// surface identity rather than by a colour threshold.
#include <cstdint>
#include <string>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/image.hpp"
#include "assets/synth/object.hpp"

namespace splatpose::synth {

// Colour patch on the surface: every surface point within an irregular blob around
// `centre` takes the stain colour.
struct Stain {
  Vec3 centre;
  float radius = 0.05f;
  Vec3 colour;           // linear RGB, mixed in with `opacity`
  float opacity = 0.9f;
  float darken = 0;      // > 0: low-contrast stain, albedo scaled by (1 - darken) instead
  std::array<Vec3, 3> wave_dir{};  // radius modulation, so blobs are not spheres
  std::array<float, 3> wave_phase{};
  float wave_amp = 0.25f;
};
bool stain_contains(const Stain& s, Vec3 p);
Vec3 stain_albedo(const Stain& s, Vec3 albedo);

struct Defect {
  std::string type = "good";          // "good", "Burrs", "Stains", "Missing"
  std::vector<std::uint8_t> removed;  // Missing: per part, 1 = absent
  std::vector<Primitive> burrs;       // Burrs: extra geometry attached to the surface
  std::vector<Stain> stains;
};

struct View {
  Intrinsics K;
  Pose pose;  // OpenCV world-to-camera
};

struct RenderOutput {
  Image rgb;            // 3 channels, sRGB-encoded
  Image mask;           // 1 channel, 0/1; empty for a good render
  int mask_pixels = 0;
};

// Camera ray through continuous pixel coordinates (pixel (i, j) spans [i, i+1) x [j, j+1)).
Ray camera_ray(const View& view, double u, double v);

// `supersample` (odd) x itself samples in pixels on an identity edge, one elsewhere.
RenderOutput render_view(const LegoObject& object, const View& view, const Defect* defect = nullptr,
                         int supersample = 3);

// Visible part at each pixel centre (-1 = background), row-major, at view.K's size.
std::vector<int> part_buffer(const LegoObject& object, const View& view);

// First surface of the good object along the ray through (u, v).
struct SurfacePoint {
  Vec3 p, n;
  int prim = -1, part = -1;
  float depth = 0;  // camera distance
};
bool surface_at(const LegoObject& object, const View& view, double u, double v, SurfacePoint& out);

}  // namespace splatpose::synth
