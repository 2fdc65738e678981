#pragma once
// Internal to sfm/: which reference pairs are matched during SfM.
#include <utility>
#include <vector>

#include "engine/dataset/camera.hpp"

namespace splatpose::sfm {

// For each view its k most similar views by the known poses (angle between the optical axes,
// ties broken by camera-centre distance); the union, as (i, j) with i < j, sorted.
std::vector<std::pair<int, int>> similar_pairs(const std::vector<Pose>& poses, int k);

}  // namespace splatpose::sfm
