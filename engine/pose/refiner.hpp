#pragma once
// Photometric pose refinement (SplatPose's localisation, and iNeRF's before it): the pose
// whose render best matches a photo, found by descending the training loss (L1 + D-SSIM,
// train/loss.hpp) with respect to the camera through the renderer's backward pass,
// coarse to fine over an image pyramid, from the best of several start poses.
#include <Eigen/Core>
#include <vector>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/image.hpp"
#include "engine/pose/object_twist.hpp"
#include "engine/render/backward.hpp"
#include "engine/render/device_model.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/model.hpp"
#include "engine/train/loss.hpp"
#include "engine/vk/context.hpp"

namespace splatpose::pose {

struct RefineOptions {
  // Pyramid: the finest level is the camera's size halved until its longer side is at most
  // max_side (the 2 deg / 2 % a pose needs is resolved well before full size); coarser
  // levels halve it while the shorter side stays at least coarse_side.
  int max_side = 200;
  int coarse_side = 40;
  // Given more starts than `race`, each is screened by one render at the coarsest level and
  // the first start plus the race - 1 lowest-loss others race: each takes start_iterations
  // steps there; its winner (the first start unless another is clearly lower) and the
  // finalists - 1 lowest of the others go on.
  int race = 5;
  int start_iterations = 12;
  // How many starts go on through the finer levels; the lowest at the finest level wins.
  // Each one more repeats the finer levels' descent.
  int finalists = 1;
  int iterations = 40;        // at most, per level, for each start that goes on
  int patience = 20;          // a level ends after this many steps without a lower loss
  // Adam step sizes at the coarsest level (halved at each finer one, and decaying to a
  // fifth within a level): radians of rotation about the object's centre, and fractions of
  // its distance from the camera.
  double rotation_step = 0.03;
  double translation_step = 0.03;
  float lambda_dssim = 0.2f;
};

struct Refinement {
  Pose cam_from_world;       // the best pose found, or starts[0] when none beat it
  bool improved = false;     // a pose with a lower loss than starts[0]'s at the finest level
  std::size_t start = 0;     // which start (index into starts) the result descends from
  double initial_loss = 0;   // starts[0]'s loss at the finest level
  double loss = 0;           // the result's
  int iterations = 0;        // forward + backward passes, all starts and levels
  int width = 0, height = 0; // the finest level's size
  double ms = 0;
};

// The pyramid's image sizes for a camera, coarsest first (RefineOptions' rule).
std::vector<std::pair<int, int>> pyramid_levels(const Intrinsics& camera, const RefineOptions& options);

class PoseRefiner {
 public:
  // `model` is the host copy of the Gaussians the DeviceModel given to refine() holds (its
  // positions and orientations turn the per-Gaussian gradients into the camera's).
  PoseRefiner(const gpu::Context& ctx, const splat::GaussianModel& model, const RefineOptions& options = {});

  // The pose of `query` (RGB, any size with the camera's aspect) seen by `camera`, from
  // `starts` (at least one; the first is the one to beat, e.g. PnP's or the top retrieved
  // reference's). `renderer` renders `model` (it is left holding the last level's frame).
  Refinement refine(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                    const Image& query, const std::vector<Pose>& starts);

  // The loss refine() reports for `pose`: at the finest pyramid level of `camera`.
  double fit_loss(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                  const Image& query, const Pose& pose);

  // One evaluation at `pose` against `query` at the camera's size: the loss, and its
  // gradient along object_twist.hpp's steps when `gradient` is given.
  double evaluate(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                  const Image& query, const Pose& pose, Vector6d* gradient = nullptr);

  const RefineOptions& options() const { return options_; }
  // The part's centre (object_centre of the model's positions): the pivot of the steps.
  const Eigen::Vector3d& centre() const { return centre_; }

 private:
  // The target of the loss: `query` resized to `camera`, uploaded once for every step
  // against it.
  const gpu::Buffer& upload_target(const Image& query, const Intrinsics& camera);
  // Which starts race (indices, the first start always first): all of them, or the first
  // and the race - 1 with the lowest loss at `camera` against `target`.
  std::vector<std::size_t> screen(render::Renderer& renderer, const render::DeviceModel& model,
                                  const Intrinsics& camera, const gpu::Buffer& target, const std::vector<Pose>& starts);
  // evaluate() against the target last uploaded (at `camera`'s size).
  double loss_at(render::Renderer& renderer, const render::DeviceModel& model, const Intrinsics& camera,
                 const gpu::Buffer& target, const Pose& pose, Vector6d* gradient);

  RefineOptions options_;
  std::vector<float> positions_, rotations_;
  Eigen::Vector3d centre_;
  render::Backward backward_;
  render::Gradients grads_;
  train::ImageLoss loss_;
  gpu::Commands cmd_;
  gpu::ScratchBuffer target_, grad_color_;
};

}  // namespace splatpose::pose
