#pragma once
// Plain C++ reference of the forward 3DGS rasteriser: float64, one pixel at a time,
// written for obviousness rather than speed. The device renderer is tested against it,
// so the conventions below are the specification (pipeline.md, "3DGS hyper-parameters"):
//
//  * opacity = sigmoid(logit), scale = exp(log_scale), R from the normalised quaternion
//    (w x y z), Sigma = R S S^T R^T.
//  * p_cam = R_cw p + t_cw; culled if p_cam.z <= near.
//  * EWA: tan_fov = (W / 2fx, H / 2fy); x/z and y/z clamped to +-1.3 tan_fov inside the
//    Jacobian only; cov2d = J R_cw Sigma R_cw^T J^T + 0.3 I; culled if det <= 0.
//  * mean2d = (fx x/z + cx - 0.5, fy y/z + cy - 0.5): pixel (i, j) is sampled at (i, j).
//  * radius = ceil(3 sqrt(lambda_max)), lambda_max = mid + sqrt(max(0.1, mid^2 - det));
//    tile rectangle as 3DGS getRect, half-open [rect_min, rect_max) in tiles; culled as
//    off_screen if empty (3DGS's radii == 0).
//  * culled as transparent if opacity < 1/255: no pixel can pass the alpha cut below.
//  * extent = kExtentMargin reach (sqrt(a), sqrt(c)) for cov2d (a, b, c), reach =
//    sqrt(2 ln(255 opacity)): the box around the ellipse outside which opacity exp(power)
//    < 1/255, widened by 1 % for the device, whose float conic loses bits to cancellation.
//    The rectangle keeps only the tiles the box touches, so it drops only blends the
//    alpha cut skips anyway: images equal 3DGS's (tested against render_naive, which
//    uses 3DGS's rectangle alone). Culled as transparent if that leaves it empty. A
//    Gaussian touches a pixel only if the pixel's tile lies in its rectangle.
//  * colour = max(0, SH(dir) + 0.5), dir = normalise(position - camera centre), real SH
//    in the order of 3DGS computeColorFromSH, no upper clamp.
//  * Blend order: p_cam.z ascending, ties by Gaussian index. (The device sorts by a
//    log-depth code over the frame's depth range, render::tile_keys: depths within
//    ln(max / min) / (2^bits - 1) relative may tie there, 4.2e-5 at 400 px over 2.5-5.)
//  * Per pixel front to back: skip power > 0, alpha = min(0.99, opacity exp(power)),
//    skip alpha < 1/255, stop before a Gaussian that would take T below 1e-4.
//    rgb = C + T background, alpha = 1 - T, depth = sum z alpha T (not normalised).
#include <cstddef>
#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/image.hpp"
#include "engine/splat/model.hpp"

namespace splatpose::splat {

inline constexpr double kExtentMargin = 1.01;  // shaders/include/splat_common.glsl: EXTENT_MARGIN

struct RenderSettings {
  Eigen::Vector3d background{1, 1, 1};
  double near = 0.2;
  int tile = 16;
};

struct RenderResult {
  Image rgb;    // 3 channels
  Image alpha;  // 1 channel, 1 - final transmittance
  Image depth;  // 1 channel, sum of p_cam.z * alpha * T (not divided by alpha)
};

// Why a Gaussian is not drawn (the first test that fails, in this order).
// transparent: on screen for 3DGS (its radii > 0, so it counts as visible there) but
// too faint to blend at any pixel of its rectangle.
enum class Cull { none, near_plane, degenerate, off_screen, transparent };

struct ProjectedGaussian {
  bool visible = false;  // cull == Cull::none
  Cull cull = Cull::none;
  Eigen::Vector3d p_cam = Eigen::Vector3d::Zero();
  double depth = 0;                                  // p_cam.z
  Eigen::Vector2d mean2d = Eigen::Vector2d::Zero();  // pixel coordinates, pixel (i, j) at (i, j)
  Eigen::Vector3d cov2d = Eigen::Vector3d::Zero();   // (a, b, c) = (xx, xy, yy) including the 0.3 low-pass
  Eigen::Vector3d conic = Eigen::Vector3d::Zero();   // (c, -b, a) / det
  int radius = 0;                                    // pixels (3DGS's)
  Eigen::Vector2d extent = Eigen::Vector2d::Zero();  // pixels, half-size of the alpha-cut box
  Eigen::Vector2i rect_min = Eigen::Vector2i::Zero();  // tiles, inclusive
  Eigen::Vector2i rect_max = Eigen::Vector2i::Zero();  // tiles, exclusive
  Eigen::Vector3d colour = Eigen::Vector3d::Zero();  // after + 0.5 and the clamp at 0
  double opacity = 0;                                // sigmoid(logit)
};

// The SH colour of Gaussian g seen along unit `dir` (world), before + 0.5 and clamping.
Eigen::Vector3d eval_sh_reference(const GaussianModel& model, std::size_t g, const Eigen::Vector3d& dir);

// Projection of one Gaussian. Fields after the failing test keep their defaults (e.g. a
// Gaussian culled at the near plane has no mean2d); colour and opacity are always set.
ProjectedGaussian project_reference(const GaussianModel& model, std::size_t g, const Intrinsics& intrinsics,
                                    const Pose& cam_from_world, const RenderSettings& settings = {});

// All Gaussians (index = Gaussian index), multi-threaded; same input checks as render_reference.
std::vector<ProjectedGaussian> project_all_reference(const GaussianModel& model, const Intrinsics& intrinsics,
                                                     const Pose& cam_from_world, const RenderSettings& settings = {});

// Visible Gaussians in blend order (depth ascending, ties by index).
std::vector<std::size_t> blend_order(const std::vector<ProjectedGaussian>& projected);

// Throws Error if the model does not validate, the image size is not positive, fx or fy
// is not positive, settings.tile < 1 or settings.near is negative. Uses every hardware
// thread (rows handed out in turn); the result does not depend on the thread count.
RenderResult render_reference(const GaussianModel& model, const Intrinsics& intrinsics, const Pose& cam_from_world,
                              const RenderSettings& settings = {});

// The render before the cast to float, for finite-difference tests of the backward pass:
// rgb (H*W*3, interleaved, background composited) in float64, and a fingerprint of
// every pixel's blending decisions (which Gaussians it blended, whose alpha hit the 0.99
// clamp, where it stopped). Renders of nearby parameters with equal fingerprints lie on
// one smooth piece of the image; a differing one means a cutoff was crossed in between.
// composite_reference_rgb64 composites given projections (e.g. with a perturbed mean2d).
struct ReferenceRgb64 {
  std::vector<double> rgb;
  std::uint64_t fingerprint = 0;
};
ReferenceRgb64 render_reference_rgb64(const GaussianModel& model, const Intrinsics& intrinsics,
                                      const Pose& cam_from_world, const RenderSettings& settings = {});
ReferenceRgb64 composite_reference_rgb64(const std::vector<ProjectedGaussian>& projected, const Intrinsics& intrinsics,
                                         const RenderSettings& settings = {});

}  // namespace splatpose::splat
