// The trainer end to end on a small known scene: recovery from a perturbed start, stop +
// checkpoint + resume against an uninterrupted run, NaN/Inf detection, bad options.
#include <atomic>
#include <iostream>
#include <cmath>
#include <random>

#include <nlohmann/json.hpp>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/render/renderer.hpp"
#include "testkit/orbit_views.hpp"
#include "testkit/testkit.hpp"
#include "engine/train/checkpoint.hpp"
#include "engine/train/trainer.hpp"

using namespace splatpose;
using namespace splatpose::train;

namespace {

class TrainTrainer : public testkit::DeviceTest {};

// 40 opaque-ish coloured Gaussians in a ball of radius 0.6.
splat::GaussianModel known_scene() {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<float> u(-1, 1);
  splat::GaussianModel m;
  m.resize(40);
  for (std::size_t g = 0; g < m.size(); ++g) {
    Eigen::Vector3f p;
    do p = Eigen::Vector3f(u(rng), u(rng), u(rng)); while (p.norm() > 1);
    for (int c = 0; c < 3; ++c) {
      m.positions[3 * g + c] = 0.6f * p[c];
      m.log_scales[3 * g + c] = std::log(0.12f + 0.05f * u(rng));
      m.sh_dc[3 * g + c] = 1.2f * u(rng);
    }
    m.opacity_logits[g] = 1.5f + u(rng);
    m.rotations[4 * g] = 1;
    m.rotations[4 * g + 1] = 0.3f * u(rng);
  }
  return m;
}

double mean_psnr(gpu::Context& ctx, const splat::GaussianModel& m, const std::vector<TrainingView>& views) {
  render::DeviceModel dm(ctx);
  dm.upload(m);
  render::Renderer renderer(ctx);
  double sum = 0;
  for (const TrainingView& v : views) {
    sum += testkit::psnr(renderer.render(dm, v.camera, v.cam_from_world).rgb.pixels, v.rgb.pixels);
  }
  return sum / double(views.size());
}

splat::GaussianModel perturbed(const splat::GaussianModel& m, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> n(0, 1);
  splat::GaussianModel p = m;
  for (float& x : p.positions) x += 0.06f * n(rng);
  for (float& x : p.log_scales) x += 0.3f;
  for (float& x : p.sh_dc) x += 0.5f * n(rng);
  for (float& x : p.opacity_logits) x -= 1.5f;
  return p;
}

TrainOptions fixed_topology(int iterations) {
  TrainOptions o;
  o.iterations = iterations;
  o.densify_until = 0;  // no densification or opacity reset: the topology is known
  o.max_sh_degree = 0;
  o.position_lr_steps = 30000;  // the 3DGS default horizon: the rate stays near its start
  return o;
}

TEST_F(TrainTrainer, RecoversAKnownSceneFromAPerturbedStart) {
  const splat::GaussianModel truth = known_scene();
  const std::vector<TrainingView> views = testkit::orbit_views(ctx(), truth, 6, 48);
  const splat::GaussianModel start = perturbed(truth, 5);
  const double before = mean_psnr(ctx(), start, views);
  TrainOptions o = fixed_topology(500);
  int reports = 0;
  o.progress_every = 100;
  o.on_progress = [&](const Progress& p) {
    ++reports;
    EXPECT_EQ(p.iterations, 500);
    EXPECT_EQ(p.gaussians, 40u);
    EXPECT_GT(p.its_per_s, 0);
  };
  const TrainResult r = train_gaussians(ctx(), views, start, o);
  const double after = mean_psnr(ctx(), r.model, views);
  EXPECT_EQ(r.iterations_done, 500);
  EXPECT_FALSE(r.interrupted);
  EXPECT_EQ(reports, 5);
  EXPECT_EQ(r.model.size(), 40u);
  std::cout << "PSNR on the training views: start " << before << " dB, after 500 iterations " << after << " dB\n";
  // Measured on lavapipe: 24.0 dB at the start, 42.7 dB after 600 iterations.
  EXPECT_LT(before, 26.0);
  // The bar: 35 dB on the training views (float renders of the true scene as targets).
  EXPECT_GT(after, 35.0) << "PSNR before " << before;
  EXPECT_GT(after - before, 10.0);
  EXPECT_NEAR(r.final_psnr, after, 6.0);
  bool has_forward = false, has_backward = false, has_optimizer = false;
  for (const gpu::StageTime& s : r.stage_ms_per_iteration) {
    has_forward |= s.name == "forward";
    has_backward |= s.name == "backward";
    has_optimizer |= s.name == "optimizer";
  }
  if (ctx().info().timestamps) {
    EXPECT_TRUE(has_forward && has_backward && has_optimizer);
  }
}

TEST_F(TrainTrainer, StopCheckpointAndResumeContinueTheRun) {
  const splat::GaussianModel truth = known_scene();
  const std::vector<TrainingView> views = testkit::orbit_views(ctx(), truth, 4, 32);
  const splat::GaussianModel start = perturbed(truth, 6);
  TrainOptions o;
  o.iterations = 60;
  o.densify_from = 5;
  o.densify_interval = 20;  // densifies at 20 and 40, resets opacity at 5 and 30
  o.densify_until = 50;
  o.opacity_reset_interval = 30;
  o.sh_interval = 15;
  o.grad_threshold = 2e-5f;
  o.seed = 3;
  const TrainResult straight = train_gaussians(ctx(), views, start, o);

  // Interrupted at 25 (mid interval: the statistics since 20 must survive), then resumed.
  std::atomic<bool> stop{false};
  TrainOptions a = o;
  a.checkpoint_dir = testkit::temp_dir("ckpt");
  a.stop = &stop;
  a.progress_every = 25;
  a.on_progress = [&](const Progress& p) {
    if (p.iteration == 25) stop = true;
  };
  const TrainResult first = train_gaussians(ctx(), views, start, a);
  EXPECT_TRUE(first.interrupted);
  EXPECT_EQ(first.iterations_done, 25);
  const Checkpoint c = read_checkpoint(a.checkpoint_dir);
  EXPECT_EQ(c.iteration, 25);
  EXPECT_EQ(c.model.sh_degree, 1);
  EXPECT_EQ(c.model.size(), first.model.size());
  TrainOptions b = o;
  b.checkpoint_dir = a.checkpoint_dir;
  b.resume = true;
  const TrainResult resumed = train_gaussians(ctx(), views, splat::GaussianModel{}, b);
  EXPECT_FALSE(resumed.interrupted);
  EXPECT_EQ(resumed.iterations_done, 60);
  EXPECT_EQ(read_checkpoint(a.checkpoint_dir).iteration, 60);  // final checkpoint

  // Float atomics in the backward pass make the two runs differ by rounding only.
  ASSERT_EQ(resumed.model.size(), straight.model.size()) << "a densification decision flipped";
  EXPECT_GT(straight.model.size(), start.size());  // densification did something
  EXPECT_EQ(resumed.model.sh_degree, 3);
  double max_diff = 0;
  for (std::size_t i = 0; i < straight.model.positions.size(); ++i)
    max_diff = std::max(max_diff, double(std::abs(straight.model.positions[i] - resumed.model.positions[i])));
  EXPECT_LT(max_diff, 1e-3);
  EXPECT_NEAR(resumed.final_loss, straight.final_loss, 1e-3 * straight.final_loss + 1e-5);

  // A checkpoint past the run's end is refused, not "finished" without training.
  TrainOptions shorter = b;
  shorter.iterations = 40;
  try {
    train_gaussians(ctx(), views, splat::GaussianModel{}, shorter);
    ADD_FAILURE() << "resumed a checkpoint at 60 into a run of 40";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("checkpoint.json"), std::string::npos) << e.what();
  }
  // A field of the wrong type is an error naming the file.
  const std::filesystem::path json_path = a.checkpoint_dir / "checkpoint.json";
  std::string text = read_text_file(json_path);
  const std::size_t at = text.find("\"sh_degree\": 3");
  ASSERT_NE(at, std::string::npos) << text;
  text.replace(at, std::string("\"sh_degree\": 3").size(), "\"sh_degree\": \"three\"");
  write_text_atomically(json_path, text);
  try {
    read_checkpoint(a.checkpoint_dir);
    ADD_FAILURE() << "a string sh_degree was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("checkpoint.json"), std::string::npos) << e.what();
  }
  // So is a count that is not an integer that fits: a float past int (a cast with undefined
  // behaviour if taken as it is) or a fraction.
  for (const std::string bad : {"2e90", "1.5", "-3e9"}) {
    nlohmann::json j = nlohmann::json::parse(read_text_file(json_path));
    j["sh_degree"] = 3;
    j["adam_steps"][0] = nlohmann::json::parse(bad);
    write_text_atomically(json_path, j.dump());
    try {
      read_checkpoint(a.checkpoint_dir);
      ADD_FAILURE() << "adam_steps " << bad << " was accepted";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("checkpoint.json: adam_steps[0] is not an integer"), std::string::npos)
          << e.what();
    }
  }
}

// A run that ends on a multiple of the opacity-reset interval, inside the densification
// window, must not end with the reset applied (nor densify on its last iteration).
TEST_F(TrainTrainer, LastIterationNeitherResetsOpacityNorDensifies) {
  const splat::GaussianModel truth = known_scene();
  const std::vector<TrainingView> views = testkit::orbit_views(ctx(), truth, 4, 32);
  TrainOptions o;
  o.iterations = 30;
  o.densify_from = 0;  // no white-background reset at densify_from (iterations count from 1)
  o.densify_interval = 10;
  o.densify_until = 100;  // past the end of the run
  o.opacity_reset_interval = 30;
  o.grad_threshold = 0.0f;  // every visible Gaussian would be densified at a densify step
  const TrainResult r = train_gaussians(ctx(), views, truth, o);
  ASSERT_EQ(r.iterations_done, 30);
  // Densified at 10 and 20 only (none at 30): grows, but not by a third round.
  float max_opacity = 0;
  for (float l : r.model.opacity_logits) max_opacity = std::max(max_opacity, 1 / (1 + std::exp(-l)));
  EXPECT_GT(max_opacity, 0.05f) << "the opacity reset of iteration 30 was applied to the final model";
  EXPECT_GT(r.model.size(), truth.size()) << "densification never ran, so the size check below proves nothing";
  TrainOptions shorter = o;
  shorter.iterations = 29;  // the last densification (20) is the same, so the size must be too
  EXPECT_EQ(train_gaussians(ctx(), views, truth, shorter).model.size(), r.model.size());
}

// AbsGS's statistic (the sum of per-pixel gradient magnitudes) is at least 3DGS's (the
// magnitude of the summed gradient) for every Gaussian and view, so at the first
// densification, from the same state, it selects a superset: at every threshold the
// model grows at least as much, and at some threshold strictly more.
TEST_F(TrainTrainer, AbsoluteGradientDensifiesASuperset) {
  const splat::GaussianModel truth = known_scene();
  const std::vector<TrainingView> views = testkit::orbit_views(ctx(), truth, 4, 32);
  const splat::GaussianModel start = perturbed(truth, 3);
  TrainOptions o;
  o.iterations = 11;
  o.densify_from = 0;
  o.densify_interval = 10;  // one densification, at iteration 10
  o.densify_until = 100;
  o.opacity_reset_interval = 1000;
  o.max_sh_degree = 0;
  bool strictly_more = false;
  for (float threshold : {1e-4f, 3e-4f, 1e-3f, 3e-3f, 1e-2f}) {
    o.grad_threshold = threshold;
    o.absolute_gradient = false;
    const std::size_t plain = train_gaussians(ctx(), views, start, o).model.size();
    o.absolute_gradient = true;
    const std::size_t absolute = train_gaussians(ctx(), views, start, o).model.size();
    EXPECT_GE(absolute, plain) << "threshold " << threshold;
    strictly_more = strictly_more || absolute > plain;
  }
  EXPECT_TRUE(strictly_more) << "no threshold told the two statistics apart";
}

TEST_F(TrainTrainer, NonFiniteLossOrParametersNameTheIteration) {
  const splat::GaussianModel truth = known_scene();
  std::vector<TrainingView> views = testkit::orbit_views(ctx(), truth, 2, 24);
  {
    std::vector<TrainingView> bad = views;
    for (TrainingView& v : bad) v.rgb.pixels[100] = NAN;
    try {
      train_gaussians(ctx(), bad, truth, fixed_topology(5));
      ADD_FAILURE() << "no error";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("loss became NaN at iteration 1"), std::string::npos) << e.what();
    }
  }
  {
    TrainOptions o = fixed_topology(20);
    o.opacity_lr = 3e38f;  // the second step overflows the logits
    try {
      train_gaussians(ctx(), views, perturbed(truth, 1), o);
      ADD_FAILURE() << "no error";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("opacity logits became NaN or infinite"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("iteration "), std::string::npos) << e.what();
    }
  }
}

TEST_F(TrainTrainer, RejectsBadInput) {
  const splat::GaussianModel truth = known_scene();
  std::vector<TrainingView> views = testkit::orbit_views(ctx(), truth, 1, 16);
  EXPECT_THROW(train_gaussians(ctx(), {}, truth, fixed_topology(5)), Error);
  EXPECT_THROW(train_gaussians(ctx(), views, truth, fixed_topology(0)), Error);
  EXPECT_THROW(train_gaussians(ctx(), views, splat::GaussianModel{}, fixed_topology(5)), Error);
  TrainOptions resume = fixed_topology(5);
  resume.resume = true;
  resume.checkpoint_dir = testkit::temp_dir("empty");
  EXPECT_THROW(train_gaussians(ctx(), views, truth, resume), Error);  // nothing to resume from
  views[0].rgb = Image(8, 8, 3);
  EXPECT_THROW(train_gaussians(ctx(), views, truth, fixed_topology(5)), Error);
}

}  // namespace
