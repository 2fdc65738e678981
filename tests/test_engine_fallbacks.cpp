// The fallback of every optional-feature choice, run for real: a second context that
// reports and enables none of the optional features the kernels probe for
// (ContextOptions::core_features_only), as a minimal Vulkan 1.1 device would, with the
// validation layer on. lavapipe has every feature, so without this the fallbacks would run
// only where a test forces them one by one, and nothing would show that the defaults pick
// them, that no module declares what such a device lacks, or that Kernel() refuses one that
// does.
#include <shaders/spirv.hpp>

#include <cmath>
#include <nlohmann/json.hpp>
#include <random>

#include "engine/core/error.hpp"
#include "engine/render/backward.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/reference_rasterizer.hpp"
#include "testkit/orbit_views.hpp"
#include "testkit/testkit.hpp"
#include "engine/train/trainer.hpp"

using namespace splatpose;
using A = render::DeviceModel;

namespace {

using testkit::camera_for;
using testkit::psnr;

class EngineFallbacks : public testkit::DeviceTest {
 protected:
  static gpu::Context& core() {
    static gpu::Context c([] {
      gpu::ContextOptions o;
      o.validation = true;
      o.core_features_only = true;
      return o;
    }());
    return c;
  }
  void SetUp() override {
    DeviceTest::SetUp();
    core().take_validation_messages();
  }
  void TearDown() override {
    DeviceTest::TearDown();
    std::string all;
    for (const std::string& m : core().take_validation_messages()) all += m + "\n";
    EXPECT_TRUE(all.empty()) << "Vulkan validation layer (core-features context) reported:\n" << all;
  }
};

splat::RandomSceneOptions scene_options(int w, int h) {
  splat::RandomSceneOptions o;
  o.tan_half_x = 0.6;
  o.tan_half_y = 0.6 * h / w;
  o.large_fraction = 0.02;
  o.border_fraction = 0.1;
  o.faint_fraction = 0.1;
  return o;
}

TEST_F(EngineFallbacks, ReportsNothingOptionalAndKernelRefusesModulesThatNeedIt) {
  const gpu::DeviceInfo& info = core().info();
  EXPECT_TRUE(info.core_features_only);
  EXPECT_FALSE(ctx().info().core_features_only);
  EXPECT_FALSE(info.subgroup_vote || info.subgroup_arithmetic || info.subgroup_ballot || info.subgroup_shuffle);
  EXPECT_FALSE(info.float_atomic_add_buffer || info.float_atomic_add_shared || info.int64 || info.int64_atomics_buffer);
  // Not optional, so not masked: the subgroup size and the limits.
  EXPECT_EQ(info.subgroup_size, ctx().info().subgroup_size);
  EXPECT_EQ(info.max_texel_buffer_elements, ctx().info().max_texel_buffer_elements);
  // Kernel() checks a module's capabilities against the probe before Vulkan sees it.
  const std::pair<const char*, std::span<const std::uint32_t>> needy[] = {
      {"subgroup arithmetic", spirv::render_composite_direct},
      {"float atomic add", spirv::render_composite_backward({.float_atomics = true})},
      {"subgroup vote", spirv::render_composite_backward({.reduce = true})}};
  for (const auto& [capability, module] : needy) {
    try {
      gpu::Kernel k(core(), {.name = "needy", .spirv = module, .bindings = gpu::storage_buffers(8), .push_bytes = 32});
      ADD_FAILURE() << "a kernel that needs " << capability << " was built";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(capability), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("--core-features"), std::string::npos) << e.what();
    }
  }
  // The compositor that needs subgroup arithmetic cannot be asked for either.
  EXPECT_THROW(render::Renderer(core(), {.staged = false}), Error);
}

TEST_F(EngineFallbacks, RendererPicksTheStagedCompositorAndMatchesTheReference) {
  const int w = 96, h = 80;
  const splat::RandomSceneOptions o = scene_options(w, h);
  const splat::GaussianModel scene = splat::random_scene(21, 3000, 3, o);
  const Intrinsics k = camera_for(w, h);
  const splat::RenderResult ref = splat::render_reference(scene, k, o.camera);
  render::DeviceModel model(core());
  model.upload(scene);
  render::Renderer renderer(core());
  EXPECT_TRUE(renderer.staged());
  const render::RenderedImage got = renderer.render(model, k, o.camera);
  EXPECT_GE(psnr(got.rgb.pixels, ref.rgb.pixels), 45.0);
  EXPECT_GE(psnr(got.alpha.pixels, ref.alpha.pixels), 45.0);
}

struct Grads {
  std::array<std::vector<float>, A::kAttributes> attr;
  std::vector<float> mean2d;
};

Grads backward(gpu::Context& c, const splat::GaussianModel& scene, const Intrinsics& k, const Pose& pose,
               const std::vector<float>& G) {
  render::DeviceModel model(c);
  model.upload(scene);
  render::Renderer renderer(c);
  renderer.forward(model, k, pose);
  gpu::Buffer grad_color(c, G.size() * sizeof(float), "dL/dcolour");
  grad_color.upload(G);
  render::Gradients grads(c);
  render::Backward backward(c);
  gpu::Commands cmd(c);
  backward.record(cmd, renderer, model, grad_color, grads);
  cmd.submit_and_wait();
  Grads out;
  for (int a = 0; a < A::kAttributes; ++a)
    out.attr[a] = grads.buffer(A::Attribute(a)).download<float>(scene.size() * A::kFloats[a]);
  out.mean2d = grads.mean2d().download<float>(2 * scene.size());
  return out;
}

// The default backward here is compare-and-swap without the subgroup reduction; on the
// full context it is float atomics with it (on lavapipe). Same sums, other order.
TEST_F(EngineFallbacks, BackwardFallbackMatchesTheFullFeaturedDevice) {
  const int w = 64, h = 48;
  splat::RandomSceneOptions o = scene_options(w, h);
  o.log_scale_mean = -2.5;
  const splat::GaussianModel scene = splat::random_scene(5, 400, 3, o);
  const Intrinsics k = camera_for(w, h);
  std::mt19937 rng(3);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  std::vector<float> G(std::size_t(w) * h * 3);
  for (float& v : G) v = u(rng);
  const Grads full = backward(ctx(), scene, k, o.camera, G), fallback = backward(core(), scene, k, o.camera, G);
  for (int a = 0; a <= A::kAttributes; ++a) {
    const std::vector<float>& x = a < A::kAttributes ? full.attr[a] : full.mean2d;
    const std::vector<float>& y = a < A::kAttributes ? fallback.attr[a] : fallback.mean2d;
    float scale = 0;
    std::size_t nonzero = 0, bad = 0;
    for (float f : x) scale = std::max(scale, std::abs(f)), nonzero += f != 0;
    for (std::size_t i = 0; i < x.size(); ++i) bad += std::abs(x[i] - y[i]) > 1e-4f * std::abs(x[i]) + 1e-5f * scale;
    EXPECT_GT(nonzero, x.size() / 4) << "attribute " << a;
    EXPECT_EQ(bad, 0u) << "attribute " << a << " (" << A::kAttributes << " = mean2d)";
  }
}

// Training end to end (forward, loss, backward, Adam, densification, opacity reset) on the
// fallbacks ends where the full-featured device does.
TEST_F(EngineFallbacks, TrainingOnTheFallbacksMatchesTheFullFeaturedDevice) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<float> u(-1, 1);
  splat::GaussianModel truth;
  truth.resize(30);
  for (std::size_t g = 0; g < truth.size(); ++g) {
    for (int c = 0; c < 3; ++c) {
      truth.positions[3 * g + c] = 0.5f * u(rng);
      truth.log_scales[3 * g + c] = std::log(0.12f + 0.04f * u(rng));
      truth.sh_dc[3 * g + c] = 1.2f * u(rng);
    }
    truth.opacity_logits[g] = 2.0f;
    truth.rotations[4 * g] = 1;
  }
  // The targets come from the full-featured context.
  const std::vector<train::TrainingView> views = testkit::orbit_views(ctx(), truth, 4, 40);
  splat::GaussianModel start = truth;
  for (float& x : start.positions) x += 0.05f * u(rng);
  for (float& x : start.sh_dc) x += 0.4f * u(rng);
  for (float& x : start.opacity_logits) x -= 1.0f;
  train::TrainOptions o;
  o.iterations = 120;
  o.seed = 3;
  o.max_sh_degree = 1;
  o.sh_interval = 60;
  o.densify_from = 20;
  o.densify_interval = 40;
  o.densify_until = 100;
  o.opacity_reset_interval = 80;
  o.grad_threshold = 1e-6f;  // densify something
  o.position_lr_steps = 30000;
  const train::TrainResult full = train::train_gaussians(ctx(), views, start, o);
  const train::TrainResult fallback = train::train_gaussians(core(), views, start, o);
  EXPECT_GT(fallback.model.size(), start.size()) << "densification ran";
  // Float summation order differs (atomics vs compare-and-swap), so a threshold decision
  // may flip; the end state must still agree closely.
  EXPECT_NEAR(double(fallback.model.size()), double(full.model.size()), 0.05 * double(full.model.size()));
  EXPECT_GT(fallback.final_psnr, 20.0);
  EXPECT_NEAR(fallback.final_psnr, full.final_psnr, 1.0);
}

TEST(EngineFallbacksCli, DevicesReportTheMask) {
  const testkit::CliResult r = testkit::run_cli({"--core-features", "devices", "--json"});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const nlohmann::json j = nlohmann::json::parse(r.output);
  ASSERT_FALSE(j["devices"].empty());
  for (const nlohmann::json& d : j["devices"]) {
    EXPECT_TRUE(d["core_features_only"].get<bool>());
    EXPECT_FALSE(d["subgroup_ops"]["arithmetic"].get<bool>());
    EXPECT_FALSE(d["float_atomics"]["buffer_add_f32"].get<bool>());
    EXPECT_FALSE(d["int64"].get<bool>());
  }
}

}  // namespace
