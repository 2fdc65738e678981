// The device backward passes (render/backward.hpp) against central finite differences of
// the float64 reference renderer (splat/reference_rasterizer.hpp) on tiny scenes.
//
// Loss: L = sum(G * colour) for a random dL/dcolour image G in [-1, 1], background
// (0.2, 0.5, 0.9) so that the background term is checked per channel.
//
// Finite differences: the parameters are floats; each is moved by +-h in float and the
// quotient uses the float values actually reached, so the step is exact and the reference
// is evaluated in float64 from there. h = 1e-3 for every parameter (world units for
// positions, Gaussians are 0.05-1 world units wide, so the O(h^2) truncation error is
// below 1e-5 relative) and 1e-3 px for mean2d. The sum over pixels of each pixel's
// |dL/d mean2d| (the AbsGS statistic) is checked with the same per-pixel quotients.
// L is piecewise smooth: a Gaussian crossing the 1/255 cutoff, the 0.99 alpha clamp or the
// T < 1e-4 stop at some pixel (the reference's blend fingerprint changes), or its colour
// crossing the clamp at 0, or its centre crossing the 1.3 tan(fov/2) Jacobian clamp within
// the step makes the quotient meaningless. Such a parameter is retried with h / 16 and,
// if still across a cutoff, not compared (counted; each test requires >= 90 % compared).
//
// Tolerance: |device - fd| <= 2e-3 |fd| + 2e-4 max|fd| (max over the same attribute of the
// scene). The device computes in float32: dividing the final transmittance back through
// up to ~20 Gaussians, inverting 2x2 covariances whose determinant cancels, and summing
// hundreds of pixel terms each give relative errors of 1e-5..1e-4; the absolute part
// covers gradients that are sums of large cancelling terms (their float32 error scales
// with the terms, not the sum). The FD error is orders of magnitude below both.
#include <cmath>

#include <algorithm>
#include <array>
#include <cstdio>
#include <random>
#include <sstream>
#include <string>

#include <Eigen/Geometry>

#include "engine/core/error.hpp"
#include "engine/render/backward.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/reference_rasterizer.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;
using A = render::DeviceModel;

namespace {

using testkit::camera_for;

class RenderBackward : public testkit::DeviceTest {};

const Eigen::Vector3d kBackground(0.2, 0.5, 0.9);

Pose tilted_camera() {
  Pose p;
  p.R = Eigen::AngleAxisd(0.3, Eigen::Vector3d(1, 2, 3).normalized()).toRotationMatrix();
  p.t = Eigen::Vector3d(0.1, -0.2, 0.3);
  return p;
}

void add_gaussian(splat::GaussianModel& m, const Eigen::Vector3d& p, const Eigen::Vector3d& log_scale,
                  const Eigen::Vector4d& q, double logit, const Eigen::Vector3d& dc) {
  for (int i = 0; i < 3; ++i) {
    m.positions.push_back(float(p[i]));
    m.log_scales.push_back(float(log_scale[i]));
    m.sh_dc.push_back(float(dc[i]));
  }
  for (int i = 0; i < 4; ++i) m.rotations.push_back(float(q[i]));
  m.opacity_logits.push_back(float(logit));
  for (int i = 0; i < splat::kShRestPerGaussian; ++i) m.sh_rest.push_back(0.0f);
}

// The parameter (attribute a, Gaussian g, component i) of a host model, in device layout
// order (SH rest: channel c = i / 15, coefficient k = i % 15 + 1).
float& param(splat::GaussianModel& m, int a, std::size_t g, int i) {
  switch (a) {
    case A::kPositions: return m.positions[3 * g + i];
    case A::kLogScales: return m.log_scales[3 * g + i];
    case A::kRotations: return m.rotations[4 * g + i];
    case A::kOpacity: return m.opacity_logits[g];
    case A::kShDc: return m.sh_dc[3 * g + i];
    default: return m.rest(g, a - A::kShRestR, i + 1);
  }
}

const char* kNames[] = {"position", "log-scale", "rotation", "opacity logit", "SH DC", "SH rest R", "SH rest G",
                        "SH rest B", "mean2d", "|mean2d|"};

struct DeviceGradients {
  std::array<std::vector<float>, A::kAttributes> attr;
  std::vector<float> mean2d, mean2d_abs;
};

DeviceGradients device_backward(gpu::Context& ctx, render::Renderer& renderer, const render::DeviceModel& model,
                                const Intrinsics& k, const Pose& pose, const std::vector<float>& G,
                                const render::BackwardOptions& options) {
  render::RenderOptions ro;
  ro.background = kBackground.cast<float>();
  renderer.forward(model, k, pose, ro);
  gpu::Buffer grad_color(ctx, G.size() * sizeof(float), "dL/dcolour");
  grad_color.upload(G);
  render::Gradients grads(ctx);
  render::Backward backward(ctx);
  gpu::Commands cmd(ctx);
  backward.record(cmd, renderer, model, grad_color, grads, options);
  cmd.submit_and_wait();
  DeviceGradients out;
  const std::size_t n = model.size();
  EXPECT_EQ(grads.size(), n);
  for (int a = 0; a < A::kAttributes; ++a) out.attr[a] = grads.buffer(A::Attribute(a)).download<float>(n * A::kFloats[a]);
  out.mean2d = grads.mean2d().download<float>(2 * n);
  out.mean2d_abs = grads.mean2d_abs().download<float>(2 * n);
  return out;
}

splat::RenderSettings settings() {
  splat::RenderSettings s;
  s.background = kBackground;
  return s;
}

double loss(const splat::ReferenceRgb64& r, const std::vector<float>& G) {
  double L = 0;
  for (std::size_t i = 0; i < G.size(); ++i) L += double(G[i]) * r.rgb[i];
  return L;
}

// Per-Gaussian non-smooth states the fingerprint does not see: colour channels clamped at
// 0, Jacobian clamps in x and y.
int kinks(const splat::GaussianModel& m, std::size_t g, const Intrinsics& k, const Pose& pose) {
  const splat::ProjectedGaussian p = splat::project_reference(m, g, k, pose, settings());
  Eigen::Vector3d dir = Eigen::Vector3d(m.positions[3 * g], m.positions[3 * g + 1], m.positions[3 * g + 2]) - pose.center();
  const Eigen::Vector3d sh = splat::eval_sh_reference(m, g, dir.normalized());
  int bits = 0;
  for (int c = 0; c < 3; ++c) bits |= (sh[c] + 0.5 > 0 ? 1 : 0) << c;
  bits |= (std::abs(p.p_cam.x() / p.p_cam.z()) > 1.3 * k.width / (2 * k.fx) ? 1 : 0) << 3;
  bits |= (std::abs(p.p_cam.y() / p.p_cam.z()) > 1.3 * k.height / (2 * k.fy) ? 1 : 0) << 4;
  return bits;
}

struct Comparison {
  std::size_t compared = 0, skipped = 0, failed = 0, nonzero = 0;
  double worst_ratio = 0;  // max of |device - fd| / tolerance
  std::string first_failure, failed_attributes;
};

void compare(Comparison& c, const std::vector<double>& fd, const std::vector<float>& dev, const std::vector<bool>& ok,
             const std::string& what, const std::vector<bool>* inactive = nullptr, double rtol = 2e-3,
             double atol = 2e-4) {
  double scale = 0;
  for (std::size_t i = 0; i < fd.size(); ++i)
    if (ok[i]) scale = std::max(scale, std::abs(fd[i]));
  const std::size_t failed_before = c.failed;
  for (std::size_t i = 0; i < fd.size(); ++i) {
    // Parameters the forward ignores (SH above the active degree) must get exactly 0, and
    // are not counted as compared: they would pad the share of compared parameters.
    if (inactive && (*inactive)[i]) {
      if (dev[i] != 0.0f && c.failed++ == 0)
        c.first_failure = what + "[" + std::to_string(i) + "]: inactive, device " + std::to_string(dev[i]);
      continue;
    }
    if (!ok[i]) {
      ++c.skipped;
      continue;
    }
    ++c.compared;
    c.nonzero += std::abs(fd[i]) > 1e-6 * scale ? 1 : 0;
    const double tol = rtol * std::abs(fd[i]) + atol * scale + 1e-12;
    const double err = std::abs(double(dev[i]) - fd[i]);
    c.worst_ratio = std::max(c.worst_ratio, err / tol);
    if (err > tol) {
      if (c.failed++ == 0)
        c.first_failure = what + "[" + std::to_string(i) + "]: device " + std::to_string(dev[i]) + ", finite difference " +
                          std::to_string(fd[i]) + " (scale " + std::to_string(scale) + ")";
    }
  }
  if (c.failed > failed_before) c.failed_attributes += " " + what + ": " + std::to_string(c.failed - failed_before);
}

// Compares every gradient of `scene` with central finite differences of the reference.
void check_scene(gpu::Context& ctx, const splat::GaussianModel& scene, const Intrinsics& k, const Pose& pose,
                 std::uint64_t seed, const std::string& label) {
  std::mt19937 rng{std::uint32_t(seed)};
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  std::vector<float> G(std::size_t(k.width) * k.height * 3);
  for (float& v : G) v = u(rng);

  render::DeviceModel model(ctx);
  model.upload(scene);
  render::Renderer renderer(ctx);
  const DeviceGradients dev = device_backward(ctx, renderer, model, k, pose, G, {});

  const splat::RenderSettings s = settings();
  const std::uint64_t base_fp = splat::render_reference_rgb64(scene, k, pose, s).fingerprint;
  const std::size_t n = scene.size();
  const int rest_k = splat::sh_rest_per_channel(scene.sh_degree);
  splat::GaussianModel m = scene;
  Comparison total;
  for (int a = 0; a < A::kAttributes; ++a) {
    const std::size_t per = A::kFloats[a];
    std::vector<double> fd(n * per, 0.0);
    std::vector<bool> ok(n * per, true), inactive(n * per, false);
    for (std::size_t g = 0; g < n; ++g) {
      const int base_kinks = kinks(m, g, k, pose);
      for (std::size_t i = 0; i < per; ++i) {
        if (a >= A::kShRestR && int(i) >= rest_k) {
          inactive[g * per + i] = true;
          continue;
        }
        float& v = param(m, a, g, int(i));
        const float orig = v;
        bool smooth = false;
        for (float h : {1e-3f, 1e-3f / 16}) {
          v = orig + h;
          const float up = v;
          const auto rp = splat::render_reference_rgb64(m, k, pose, s);
          const bool kp = kinks(m, g, k, pose) == base_kinks;
          v = orig - h;
          const float dn = v;
          const auto rm = splat::render_reference_rgb64(m, k, pose, s);
          const bool km = kinks(m, g, k, pose) == base_kinks;
          v = orig;
          if (rp.fingerprint == base_fp && rm.fingerprint == base_fp && kp && km) {
            fd[g * per + i] = (loss(rp, G) - loss(rm, G)) / (double(up) - double(dn));
            smooth = true;
            break;
          }
        }
        ok[g * per + i] = smooth;
      }
    }
    compare(total, fd, dev.attr[a], ok, kNames[a], &inactive);
  }

  // mean2d: perturb the reference projection's pixel mean (rectangles fixed), NDC units;
  // |mean2d|: the same quotient per pixel, its magnitude summed over the pixels.
  auto projected = splat::project_all_reference(scene, k, pose, s);
  std::vector<double> fd(2 * n, 0.0), fd_abs(2 * n, 0.0);
  std::vector<bool> ok(2 * n, true);
  for (std::size_t g = 0; g < n; ++g) {
    if (!projected[g].visible) continue;
    for (int i = 0; i < 2; ++i) {
      const double orig = projected[g].mean2d[i];
      bool smooth = false;
      for (double h : {1e-3, 1e-3 / 16}) {
        projected[g].mean2d[i] = orig + h;
        const auto rp = splat::composite_reference_rgb64(projected, k, s);
        projected[g].mean2d[i] = orig - h;
        const auto rm = splat::composite_reference_rgb64(projected, k, s);
        projected[g].mean2d[i] = orig;
        if (rp.fingerprint == base_fp && rm.fingerprint == base_fp) {
          const double ndc = 0.5 * (i == 0 ? k.width : k.height);
          fd[2 * g + i] = (loss(rp, G) - loss(rm, G)) / (2 * h) * ndc;
          for (std::size_t px = 0; px < G.size() / 3; ++px) {
            double d = 0;
            for (std::size_t c = 3 * px; c < 3 * px + 3; ++c) d += double(G[c]) * (rp.rgb[c] - rm.rgb[c]);
            fd_abs[2 * g + i] += std::abs(d) / (2 * h) * ndc;
          }
          smooth = true;
          break;
        }
      }
      ok[2 * g + i] = smooth;
    }
  }
  compare(total, fd, dev.mean2d, ok, kNames[8]);
  compare(total, fd_abs, dev.mean2d_abs, ok, kNames[9]);
  // Each sum of magnitudes bounds the magnitude of the sum.
  for (std::size_t i = 0; i < 2 * n; ++i)
    EXPECT_GE(dev.mean2d_abs[i], std::abs(dev.mean2d[i]) * (1 - 1e-5f)) << label << " " << kNames[9] << "[" << i << "]";

  std::printf("[backward %s] %zu Gaussians %dx%d degree %d: %zu gradients compared (%zu nonzero), %zu skipped at a "
              "cutoff, worst error %.2f of the tolerance\n",
              label.c_str(), n, k.width, k.height, scene.sh_degree, total.compared, total.nonzero, total.skipped,
              total.worst_ratio);
  // At least half the active parameters (14 + 3 rest coefficients per channel and Gaussian)
  // must have a nonzero gradient, or the scene tests little.
  EXPECT_GE(double(total.nonzero), 0.5 * double(n * (14 + 3 * rest_k))) << label;
  EXPECT_EQ(total.failed, 0u) << label << ": " << total.failed << " gradients off (" << total.failed_attributes
                             << "); first: " << total.first_failure;
  EXPECT_GE(double(total.compared), 0.9 * double(total.compared + total.skipped)) << label;
}

splat::GaussianModel fd_scene(std::uint64_t seed, std::size_t n, int degree, const Intrinsics& k, const Pose& pose) {
  splat::RandomSceneOptions o;
  o.camera = pose;
  o.tan_half_x = 0.5;
  o.tan_half_y = 0.5 * k.height / k.width;
  o.depth_min = 2.0;
  o.depth_max = 4.0;
  o.log_scale_mean = std::log(3.0 * 3.0 / k.fx);  // ~3 px standard deviation at z = 3
  o.log_scale_stddev = 0.35;
  o.border_fraction = 0.15;
  splat::GaussianModel m = splat::random_scene(seed, n, degree, o);
  const Eigen::Matrix3d world_from_cam = pose.R.transpose();
  auto world = [&](const Eigen::Vector3d& cam) -> Eigen::Vector3d { return world_from_cam * (cam - pose.t); };
  // Red channel clamped at 0 whatever the view direction (no gradient to its SH).
  add_gaussian(m, world({0.05, 0.0, 2.5}), Eigen::Vector3d::Constant(std::log(0.08)), {0.9, 0.1, -0.2, 0.3}, 1.0,
               {-4.0, 0.5, 1.0});
  // Centre well outside the 1.3 tan(fov/2) cone, wide enough to reach into the image.
  const double z = 3.0, x = 0.9 * z;
  add_gaussian(m, world({x, 0.1, z}), Eigen::Vector3d(std::log(0.28 * z), std::log(0.2 * z), std::log(0.1 * z)),
               {0.8, -0.3, 0.2, 0.1}, 2.0, {0.3, -0.2, 0.6});
  // Opacity 0.9975 and ~10 px wide: alpha clamped at 0.99 over the pixels nearest its
  // centre (no gradient through the clamp there), smooth elsewhere.
  add_gaussian(m, world({-0.1, 0.05, 2.2}), Eigen::Vector3d(std::log(0.4), std::log(0.3), std::log(0.2)),
               {0.7, 0.2, 0.4, -0.1}, 6.0, {0.4, 0.9, -0.3});
  return m;
}

TEST_F(RenderBackward, MatchesFiniteDifferencesForEveryShDegree) {
  struct Case {
    std::size_t n;
    int width, height, degree;
  };
  const Case cases[] = {{6, 24, 20, 0}, {14, 40, 30, 1}, {22, 48, 36, 2}, {36, 64, 48, 3}};
  const Pose pose = tilted_camera();
  for (const Case& c : cases) {
    const Intrinsics k = camera_for(c.width, c.height);
    const splat::GaussianModel scene = fd_scene(100 + c.degree, c.n, c.degree, k, pose);
    check_scene(ctx(), scene, k, pose, 7 + c.degree, "random");
  }
}

// Many large Gaussians over one spot: most pixels stop at T < 1e-4 long before the last
// Gaussian, so the backward must start each pixel at its own last entry.
TEST_F(RenderBackward, EarlyTerminationUnderManyOverlappingGaussians) {
  const Intrinsics k = camera_for(32, 24);
  const Pose pose = tilted_camera();
  splat::GaussianModel m;
  m.sh_degree = 1;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Eigen::Matrix3d world_from_cam = pose.R.transpose();
  for (int i = 0; i < 48; ++i) {
    const double z = 2.0 + 0.04 * i;
    const Eigen::Vector3d cam(0.05 * u(rng) * z, 0.05 * u(rng) * z, z);
    add_gaussian(m, world_from_cam * (cam - pose.t), Eigen::Vector3d::Constant(std::log(0.25 * z)) + 0.2 * Eigen::Vector3d(u(rng), u(rng), u(rng)),
                 {1.0 + 0.3 * u(rng), 0.3 * u(rng), 0.3 * u(rng), 0.3 * u(rng)}, 1.5 + u(rng),
                 {u(rng), u(rng), u(rng)});
    for (int c = 0; c < 3; ++c)
      for (int kk = 1; kk <= 3; ++kk) m.rest(m.size() - 1, c, kk) = float(0.2 * u(rng));
  }
  // Stopped pixels: final T below 1e-3 with Gaussians left behind them.
  const splat::RenderResult ref = splat::render_reference(m, k, pose, settings());
  std::size_t opaque = 0;
  for (float a : ref.alpha.pixels) opaque += a > 0.999f ? 1 : 0;
  EXPECT_GT(opaque, ref.alpha.pixels.size() / 2);
  check_scene(ctx(), m, k, pose, 11, "overlapping");
}

// Float atomics and compare-and-swap, each with and without the subgroup reduction, one
// pixel or a column per invocation, and the projection's texel or storage-buffer reads give
// the same gradients up to float summation order (the finite-difference tests above check
// the device's default variant).
TEST_F(RenderBackward, AtomicAndCompareAndSwapAgree) {
  const Intrinsics k = camera_for(64, 48);
  const Pose pose = tilted_camera();
  splat::RandomSceneOptions o;
  o.camera = pose;
  o.tan_half_x = 0.55;
  o.tan_half_y = 0.55 * 48 / 64;
  o.log_scale_mean = -2.5;
  o.large_fraction = 0.02;
  o.border_fraction = 0.1;
  const splat::GaussianModel scene = splat::random_scene(3, 400, 3, o);
  render::DeviceModel model(ctx());
  model.upload(scene);
  render::Renderer renderer(ctx());
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  std::vector<float> G(std::size_t(k.width) * k.height * 3);
  for (float& v : G) v = u(rng);

  std::vector<render::BackwardOptions> variants;
  for (bool cas : {false, true})
    for (bool reduce : {false, true})
      for (bool direct : {false, true}) {
        if (!cas && !ctx().info().float_atomic_add_buffer) continue;
        if (reduce && !render::supports_subgroup_reduce(ctx().info())) continue;
        variants.push_back({cas, reduce, direct});
      }
  ASSERT_GE(variants.size(), 4u) << "needs at least the CAS path with and without the reduction, one pixel or a column per invocation";
  const DeviceGradients first = device_backward(ctx(), renderer, model, k, pose, G, variants[0]);
  double nonzero = 0;
  for (float v : first.attr[A::kPositions]) nonzero += v != 0 ? 1 : 0;
  EXPECT_GT(nonzero, 0.3 * double(first.attr[A::kPositions].size()));
  auto expect_same = [&](const DeviceGradients& other, const std::string& what) {
    for (int a = 0; a <= A::kAttributes + 1; ++a) {
      auto pick = [&](const DeviceGradients& d) -> const std::vector<float>& {
        return a < A::kAttributes ? d.attr[a] : a == A::kAttributes ? d.mean2d : d.mean2d_abs;
      };
      const std::vector<float>& x = pick(first);
      const std::vector<float>& y = pick(other);
      float scale = 0;
      for (float f : x) scale = std::max(scale, std::abs(f));
      std::size_t bad = 0;
      for (std::size_t i = 0; i < x.size(); ++i) bad += std::abs(x[i] - y[i]) > 1e-4f * std::abs(x[i]) + 1e-5f * scale;
      EXPECT_EQ(bad, 0u) << kNames[a] << ": " << what << " vs cas=" << *variants[0].force_cas
                         << " reduce=" << *variants[0].subgroup_reduce << " direct=" << *variants[0].direct;
    }
  };
  for (std::size_t v = 1; v < variants.size(); ++v) {
    std::ostringstream what;
    what << "variant cas=" << *variants[v].force_cas << " reduce=" << *variants[v].subgroup_reduce
         << " direct=" << *variants[v].direct;
    expect_same(device_backward(ctx(), renderer, model, k, pose, G, variants[v]), what.str());
  }
  // The projection kernels' two input paths (forward and backward): texel reads, the CPU
  // drivers' default, and storage-buffer reads, the GPUs'.
  render::Renderer other_reads(ctx(), {.texel_reads = !renderer.takes_texel_reads(model.size())});
  ASSERT_NE(other_reads.takes_texel_reads(model.size()), renderer.takes_texel_reads(model.size()));
  expect_same(device_backward(ctx(), other_reads, model, k, pose, G, variants[0]),
              other_reads.takes_texel_reads(model.size()) ? "texel reads" : "storage-buffer reads");
}

// The trainer's view: forward() leaves colour/alpha on the device (equal to render()), a
// model bound to external buffers renders like the uploaded one, bad calls are errors.
TEST_F(RenderBackward, ForwardBuffersAndExternalBinding) {
  const Intrinsics k = camera_for(40, 30);
  splat::RandomSceneOptions o;
  const splat::GaussianModel scene = splat::random_scene(9, 200, 2, o);
  render::DeviceModel model(ctx());
  model.upload(scene);
  render::Renderer renderer(ctx());
  const render::RenderedImage img = renderer.render(model, k, o.camera);
  renderer.forward(model, k, o.camera);
  EXPECT_EQ(renderer.color_buffer().download<float>(img.rgb.pixels.size()), img.rgb.pixels);
  EXPECT_EQ(renderer.alpha_buffer().download<float>(img.alpha.pixels.size()), img.alpha.pixels);

  std::array<const gpu::Buffer*, A::kAttributes> external{};
  for (int a = 0; a < A::kAttributes; ++a) external[a] = &model.buffer(A::Attribute(a));
  render::DeviceModel view(ctx());
  view.bind_external(external, scene.size(), 2);
  EXPECT_EQ(renderer.render(view, k, o.camera).rgb.pixels, img.rgb.pixels);
  view.bind_external(external, scene.size(), 0);  // a lower active degree renders differently
  EXPECT_NE(renderer.render(view, k, o.camera).rgb.pixels, img.rgb.pixels);
  EXPECT_THROW(view.bind_external(external, scene.size() + 1000, 2), Error);
  EXPECT_THROW(view.bind_external(external, scene.size(), 4), Error);
  external[A::kOpacity] = nullptr;
  EXPECT_THROW(view.bind_external(external, scene.size(), 2), Error);

  render::Renderer fresh(ctx());
  EXPECT_THROW(fresh.color_buffer(), Error);
  render::Gradients grads(ctx());
  render::Backward backward(ctx());
  gpu::Commands cmd(ctx());
  gpu::Buffer small(ctx(), 16, "too small");
  EXPECT_THROW(backward.record(cmd, fresh, model, small, grads), Error);
  renderer.forward(model, k, o.camera);
  EXPECT_THROW(backward.record(cmd, renderer, model, small, grads), Error);
}

}  // namespace
