#pragma once
// LEGO-like toy assemblies built on a stud grid from a seed, turned into primitives.
#include <cstdint>
#include <string>
#include <vector>

#include "assets/synth/geometry.hpp"

namespace splatpose::synth {

struct Part {
  std::string kind;           // "brick", "plate", "tile", "slope", "round", "dome", "wheel", "eye", ...
  int colour = 0;             // index into LegoObject::palette; < 0 for neutral accents
  std::vector<int> links;     // parts it is attached to (stud connections, mounts)
  bool removable = false;     // removing it leaves the rest of the object in one piece
};

struct LegoObject {
  std::string shape;          // "animal", "vehicle", "robot", "building", "sculpture"
  std::vector<Part> parts;
  std::vector<Vec3> palette;  // the object's saturated colours, linear RGB
  Scene scene;                // every primitive, world frame, inside the unit sphere
  double rig_radius = 3.5;    // camera distance of the reference rig
  float stud = 0.1f;          // world size of one stud pitch (for defect sizes)
  std::uint32_t texture_seed = 0;  // solid mottling of the plastic, differs per object
};

// Shapes that may be asked for by name; an empty name picks one from the seed.
const std::vector<std::string>& shape_names();

// Throws splatpose::Error for an unknown shape name.
LegoObject build_object(std::uint64_t seed, const std::string& shape = "");

// sRGB [0,1] -> linear and back (the renderer shades in linear light).
float srgb_to_linear(float v);
float linear_to_srgb(float v);

}  // namespace splatpose::synth
