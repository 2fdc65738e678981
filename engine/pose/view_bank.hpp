#pragma once
// Virtual views of the trained part, to start a refinement from where the references are
// too far apart: a rig of a few dozen views leaves a query up to half their spacing (tens of
// degrees) from the nearest one, outside the refinement's reach, and retrieval among photos
// that far apart often ranks a look-alike side first. The bank renders the model from
// viewing directions spaced a few degrees apart over the part the rig covers, each pose an
// orbit of the nearest reference's about the part's centre (its distance and roll kept,
// so no assumption about how the rig is laid out), and ranks them against a query by
// normalised cross-correlation of small thumbnails: renders of the same model the
// refinement descends, compared without assuming a background colour.
#include <Eigen/Core>
#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/image.hpp"
#include "engine/render/device_model.hpp"
#include "engine/render/renderer.hpp"

namespace splatpose::pose {

struct ViewBankOptions {
  double spacing_deg = 8.0;  // between neighbouring viewing directions
  // Directions kept: within this many times the widest angle between a reference and its
  // nearest neighbour of some reference (views the model was trained near), clamped to
  // between the spacing and 90 degrees.
  double reach = 1.5;
  int thumb_side = 24;       // the thumbnails' longer side, pixels
};

// The viewing directions' poses: a Fibonacci sphere of directions about `centre`, each
// kept near a reference turned into that reference's pose orbited onto it.
std::vector<Pose> virtual_view_poses(const std::vector<Pose>& references, const Eigen::Vector3d& centre,
                                     const ViewBankOptions& options = {});

// Zero-mean, unit-norm RGB thumbnail of `rgb` at `width` x `height` (area averaging).
std::vector<float> view_thumbnail(const Image& rgb, int width, int height);

class ViewBank {
 public:
  // Renders `model` at every virtual_view_poses() pose with `camera` scaled to `render_size`
  // (the refinement's coarsest level) and keeps the thumbnails.
  ViewBank(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
           std::pair<int, int> render_size, const std::vector<Pose>& references, const Eigen::Vector3d& centre,
           const ViewBankOptions& options = {});

  // The k views whose thumbnails best match `query` (RGB at the camera's aspect), best first.
  std::vector<Pose> nearest(const Image& query, std::size_t k) const;

  std::size_t size() const { return poses_.size(); }
  // The time rendering it took (from_bytes: parsing it).
  double build_ms() const { return build_ms_; }

  // The bank as bytes, and back: `key` stands for what it was rendered from (the caller
  // hashes the model, camera and options into it). from_bytes gives nullopt, the reason in
  // `why`, for bytes that are not a whole, intact bank made under that key at
  // `render_size` with `options`' thumbnails.
  std::string to_bytes(std::string_view key) const;
  static std::optional<ViewBank> from_bytes(std::string_view bytes, std::string_view key,
                                            std::pair<int, int> render_size, const ViewBankOptions& options,
                                            std::string& why);

 private:
  ViewBank() = default;
  std::vector<Pose> poses_;
  std::vector<std::vector<float>> thumbs_;
  int render_w_ = 0, render_h_ = 0, thumb_w_ = 0, thumb_h_ = 0;
  double build_ms_ = 0;
};

}  // namespace splatpose::pose
