#pragma once
// Cameras and defects of a synthetic object: the reference rig, off-rig query poses and
// the defect drawn for each query. Pure functions of (object, seed, index, attempt), so a
// test can rebuild exactly what a query shows.
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "assets/synth/object.hpp"
#include "assets/synth/render.hpp"

namespace splatpose::synth {

// MAD-Sim: f = 1111.111 px at 800 px.
constexpr double kFocal800 = 1111.1111111111111;
double camera_angle_x();
Intrinsics intrinsics_for(int size);

constexpr int kRigRings = 14, kRigAzimuths = 15, kRigViews = kRigRings * kRigAzimuths;
// The polar angles (from +z, radians) the rig's rings span: the whole sphere as MAD-Sim's
// (5-175 degrees), or the upper hemisphere (5-85 degrees) of a part on a turntable seen
// from above. Queries are drawn within the same span.
struct RigSpan {
  double polar_min = 0, polar_max = 0;
};
RigSpan rig_span(const std::string& rig);  // "sphere" or "hemisphere"; throws splatpose::Error otherwise
// Camera centre of rig view i (ring i / 15, azimuth i % 15) on a sphere of `radius`.
Eigen::Vector3d rig_centre(int i, double radius, const RigSpan& span = rig_span("sphere"));
// `count` rig indices spread evenly over the rig (farthest-point order from view 0,
// returned ascending); all 210 when count >= 210.
std::vector<int> select_rig_views(int count, const RigSpan& span = rig_span("sphere"));

// World-to-camera pose looking from `centre` at `target`, world z up, `roll` in radians.
Pose look_at(const Eigen::Vector3d& centre, const Eigen::Vector3d& target, double roll = 0);

inline const std::array<std::string, 4> kQueryTypes = {"good", "Burrs", "Missing", "Stains"};

struct QueryPlan {
  std::string type;
  int index = 0;
  int attempt = 0;
  View view;
  Defect defect;
};

// Query pose and defect for (type, n) at draw `attempt`. Pose: azimuth, polar angle and
// radius within the rig's ranges, small roll, at least 2 degrees from every rig view.
QueryPlan draw_query(const LegoObject& object, std::uint64_t seed, const std::string& type, int n, int attempt,
                     int size, const RigSpan& span = rig_span("sphere"));

// Whether a rendered defect is acceptable: visible (at least min_defect_pixels, 0.04 %
// of the image) and small (at most kMaxDefectFraction).
int min_defect_pixels(int size);
bool defect_size_ok(int mask_pixels, int size);
constexpr double kMaxDefectFraction = 0.03;

}  // namespace splatpose::synth
