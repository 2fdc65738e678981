#pragma once
// What both localisation paths (localizer.cpp in process, localize_colmap.cpp through
// COLMAP) do to a query before matching: bring it to the model's camera and retrieve the
// references it most resembles. Internal to sfm/.
#include <string>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/image.hpp"
#include "sfm/index.hpp"

namespace splatpose::sfm {

// The query as the model's camera sees it: RGB at the model's size, or why not.
struct Prepared {
  bool ok = false;
  Image rgb;
  std::string message;
};
Prepared prepare(const Image& in, const Intrinsics& k);

// Whether a global descriptor is all zeros (a blank image): retrieval cannot rank it.
bool is_uniform(const std::vector<float>& global);

// Retrieval: indices of the top-k references by cosine similarity of global descriptors,
// most similar first.
std::vector<int> retrieve_references(const ReferenceIndex& index, const std::vector<float>& global, int top_k);

}  // namespace splatpose::sfm
