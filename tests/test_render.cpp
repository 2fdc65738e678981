// The device forward renderer against the float64 reference rasteriser
// (splat/reference_rasterizer.hpp) on random scenes with the hard cases mixed in.
#include <cmath>

#include <fstream>

#include "engine/dataset/transforms.hpp"
#include "engine/render/renderer.hpp"
#include "engine/splat/ply.hpp"
#include "engine/splat/reference_rasterizer.hpp"
#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;

namespace {

using testkit::camera_for;

double psnr(const Image& a, const Image& b) { return testkit::psnr(a.pixels, b.pixels); }

class Render : public testkit::DeviceTest {};

struct Case {
  std::size_t n;
  int width, height, sh_degree;
};

TEST_F(Render, MatchesReferenceOnRandomScenes) {
  const Case cases[] = {{1, 40, 30, 0}, {12, 67, 45, 1}, {300, 100, 75, 2}, {5000, 129, 97, 3}, {50000, 96, 80, 3}};
  render::DeviceModel model(ctx());
  // The staged compositor with storage-buffer projection reads (as on GPUs), the direct one
  // with the device's default (texel reads on CPU drivers).
  render::Renderer staged(ctx(), {.staged = true, .texel_reads = false});
  std::optional<render::Renderer> direct;
  if (ctx().info().subgroup_arithmetic) direct.emplace(ctx(), render::RendererOptions{.staged = false});
  EXPECT_FALSE(staged.takes_texel_reads(50000));
  if (direct) {
    EXPECT_EQ(direct->takes_texel_reads(50000), ctx().info().type == gpu::DeviceType::cpu);
  }
  std::uint64_t seed = 7;
  for (const Case& c : cases)
  for (render::Renderer* r : {&staged, direct ? &*direct : &staged}) {
    render::Renderer& renderer = *r;
    splat::RandomSceneOptions o;
    o.tan_half_x = 0.6;
    o.tan_half_y = 0.6 * c.height / c.width;
    o.behind_fraction = 0.05;
    o.large_fraction = 0.02;
    o.small_fraction = 0.05;
    o.flat_fraction = 0.05;
    o.border_fraction = 0.1;
    o.faint_fraction = 0.1;
    splat::GaussianModel scene = splat::random_scene(seed + c.n, c.n, c.sh_degree, o);
    const Intrinsics k = camera_for(c.width, c.height);
    splat::RenderResult ref = splat::render_reference(scene, k, o.camera);
    model.upload(scene);
    render::RenderedImage got = renderer.render(model, k, o.camera);
    const double p_rgb = psnr(got.rgb, ref.rgb), p_alpha = psnr(got.alpha, ref.alpha);
    EXPECT_GE(p_rgb, 45.0) << c.n << " Gaussians at " << c.width << "x" << c.height;
    EXPECT_GE(p_alpha, 45.0) << c.n << " Gaussians";
    // Depth in units of the scene depth range (5): same 45 dB bar.
    Image ref_depth = ref.depth, got_depth = got.depth;
    for (float& v : ref_depth.pixels) v /= 5.0f;
    for (float& v : got_depth.pixels) v /= 5.0f;
    EXPECT_GE(psnr(got_depth, ref_depth), 45.0) << c.n << " Gaussians";

    // Tile intersections: the sum of the reference's rectangles.
    std::size_t expect = 0, visible = 0;
    for (const auto& p : splat::project_all_reference(scene, k, o.camera)) {
      if (!p.visible) continue;
      ++visible;
      expect += std::size_t(p.rect_max.x() - p.rect_min.x()) * std::size_t(p.rect_max.y() - p.rect_min.y());
    }
    EXPECT_NEAR(double(renderer.last_stats().intersections), double(expect), 0.001 * double(expect) + 2)
        << c.n << " Gaussians";
    std::printf("[render %s] %zu Gaussians %dx%d: PSNR rgb %.1f dB alpha %.1f dB, %zu visible, %zu intersections\n", renderer.staged() ? "staged" : "direct", c.n,
                c.width, c.height, p_rgb, p_alpha, visible, renderer.last_stats().intersections);
  }
}

TEST_F(Render, EmptyModelAndBackground) {
  render::DeviceModel model(ctx());
  render::Renderer renderer(ctx());
  splat::GaussianModel empty;
  model.upload(empty);
  render::RenderOptions opt;
  opt.background = {0.25f, 0.5f, 1.0f};
  render::RenderedImage img = renderer.render(model, camera_for(33, 17), Pose{}, opt);
  ASSERT_EQ(img.rgb.width, 33);
  for (int y = 0; y < 17; ++y)
    for (int x = 0; x < 33; ++x) {
      EXPECT_EQ(img.rgb.at(x, y, 0), 0.25f);
      EXPECT_EQ(img.rgb.at(x, y, 2), 1.0f);
      EXPECT_EQ(img.alpha.at(x, y, 0), 0.0f);
    }
}

TEST_F(Render, EverythingBehindTheCamera) {
  render::DeviceModel model(ctx());
  render::Renderer renderer(ctx());
  splat::RandomSceneOptions o;
  o.behind_fraction = 1.0;
  model.upload(splat::random_scene(3, 500, 0, o));
  render::RenderedImage img = renderer.render(model, camera_for(32, 32), o.camera);
  EXPECT_EQ(renderer.last_stats().intersections, 0u);
  for (float a : img.alpha.pixels) EXPECT_EQ(a, 0.0f);
}

// Sort keys: one word while the tile index needs at most 12 bits (the tile above a log-depth
// code of at least 14 bits, rounded up to whole radix passes), two beyond that.
TEST(RenderTileKeys, PackedWhileTwelveTileBitsFit) {
  const render::TileKeys k400 = render::tile_keys(25 * 25);  // 400x400: 10 tile bits
  EXPECT_EQ(k400.words, 1u);
  EXPECT_EQ(k400.tile_shift, 14u);
  EXPECT_EQ(k400.sort_bits, 24u);  // 3 radix passes
  const render::TileKeys k200 = render::tile_keys(13 * 13);  // 200x200: 8 tile bits
  EXPECT_EQ(k200.tile_shift, 16u);
  EXPECT_EQ(k200.sort_bits, 24u);
  EXPECT_EQ(render::tile_keys(1).words, 1u);
  EXPECT_EQ(render::tile_keys(4096).words, 1u);
  EXPECT_EQ(render::tile_keys(4096).tile_shift, 20u);
  EXPECT_EQ(render::tile_keys(4096).sort_bits, 32u);
  const render::TileKeys wide = render::tile_keys(4097);
  EXPECT_EQ(wide.words, 2u);
  EXPECT_EQ(wide.sort_bits, 45u);
  EXPECT_THROW(render::packed_tile_key(wide, 0, 1.0f, 0.2f, 1000.0f), Error);

  // The tile dominates; the ends of the range take the ends of the code; within a tile,
  // depths apart by more than ln(max / min) / (2^bits - 1) (relative) stay ordered: at
  // 400 px over an object's 2.5-5 (4.2e-5) and over a near-plane-to-1000 frame (5.2e-4).
  const render::TileKeys k12 = render::tile_keys(4096);
  EXPECT_LT(render::packed_tile_key(k12, 5, 1000.0f, 0.2f, 1000.0f), render::packed_tile_key(k12, 6, 0.2f, 0.2f, 1000.0f));
  EXPECT_EQ(render::packed_tile_key(k12, 4095, 1000.0f, 0.2f, 1000.0f) >> k12.tile_shift, 4095u);
  EXPECT_EQ(render::packed_depth_code(14, 2.5f, 2.5f, 5.0f), 0u);
  EXPECT_EQ(render::packed_depth_code(14, 5.0f, 2.5f, 5.0f), (1u << 14) - 1u);
  EXPECT_EQ(render::packed_depth_code(14, 3.0f, 3.0f, 3.0f), 0u);  // one depth: no range to spread
  for (float d = 2.5f; d < 5.0f / 1.0001f; d *= 1.013f)
    EXPECT_LT(render::packed_tile_key(k400, 7, d, 2.5f, 5.0f), render::packed_tile_key(k400, 7, d * 1.0001f, 2.5f, 5.0f))
        << d;
  for (float d = 0.2f; d < 1000.0f / 1.0011f; d *= 1.37f) {
    EXPECT_LT(render::packed_tile_key(k400, 7, d, 0.2f, 1000.0f), render::packed_tile_key(k400, 7, d * 1.0011f, 0.2f, 1000.0f))
        << d;
    EXPECT_LT(render::packed_tile_key(k12, 7, d, 0.2f, 1000.0f), render::packed_tile_key(k12, 7, d * 1.00002f, 0.2f, 1000.0f))
        << d;
  }
}

// Two opaque discs 3e-4 apart in depth (above the packed keys' resolution, far below a
// pixel) in front of a third Gaussian at depth 12 that stretches the frame's depth range
// (render::tile_keys' code spreads over it): the front disc must win whichever index it
// has, with few tiles (20 depth bits), at 400 x 300 (15 bits, 4.2e-5 relative over 3-12)
// and with 4096 tiles (1024 px: 20 bits).
TEST_F(Render, CloseDepthsKeepTheirOrder) {
  render::DeviceModel model(ctx());
  render::Renderer renderer(ctx());
  ASSERT_EQ(render::tile_keys(64 * 48).tile_shift, 20u);  // 1024 x 768: 12 tile bits
  ASSERT_EQ(render::tile_keys(25 * 19).tile_shift, 15u);  // 400 x 300: 9 tile bits
  for (const int size : {64, 400, 1024})
  for (int front = 0; front < 2; ++front) {
    splat::GaussianModel scene;
    scene.resize(3);
    for (int g = 0; g < 3; ++g) {
      scene.positions[3 * g + 2] = g == 2 ? 12.0f : g == front ? 3.0f : 3.0f * 1.0003f;
      for (int a = 0; a < 3; ++a) scene.log_scales[3 * g + a] = std::log(a == 2 ? 0.01f : 1.0f);
      scene.opacity_logits[g] = 8.0f;
      for (int c = 0; c < 3; ++c)  // colour 0.5 + 0.2821 dc: front red, back blue, far green
        scene.sh_dc[3 * g + c] = c == (g == 2 ? 1 : g == front ? 0 : 2) ? 1.8f : -1.8f;
    }
    const Intrinsics k = camera_for(size, size * 3 / 4);
    const splat::RenderResult ref = splat::render_reference(scene, k, Pose{});
    model.upload(scene);
    const render::RenderedImage got = renderer.render(model, k, Pose{});
    EXPECT_GE(psnr(got.rgb, ref.rgb), 45.0) << size << " px, front Gaussian " << front;
    EXPECT_GT(got.rgb.at(size / 2, size * 3 / 8, 0), 0.9f) << size << " px, front Gaussian " << front;
    EXPECT_LT(got.rgb.at(size / 2, size * 3 / 8, 2), 0.1f) << size << " px, front Gaussian " << front;
  }
}

// visible_buffer() is 3DGS's visibility (radii > 0); tiles_buffer() what is blended. A
// Gaussian too faint to blend is visible with no tiles, as the reference's `transparent`.
TEST_F(Render, FaintGaussiansAreVisibleWithoutTiles) {
  splat::GaussianModel scene;
  scene.resize(4);
  const float pos[4][3] = {{0, 0, 3}, {0.1f, 0, 3}, {40, 0, 3}, {0, 0, -2}};  // in view, in view, aside, behind
  const float logit[4] = {2.0f, -7.0f, 2.0f, 2.0f};                           // g1: opacity 0.0009
  for (int g = 0; g < 4; ++g) {
    for (int a = 0; a < 3; ++a) {
      scene.positions[3 * g + a] = pos[g][a];
      scene.log_scales[3 * g + a] = std::log(0.05f);
    }
    scene.opacity_logits[g] = logit[g];
  }
  const Intrinsics k = camera_for(64, 48);
  render::DeviceModel model(ctx());
  render::Renderer renderer(ctx());
  model.upload(scene);
  renderer.forward(model, k, Pose{});
  const std::vector<std::uint32_t> tiles = renderer.tiles_buffer().download<std::uint32_t>(4);
  const std::vector<std::uint32_t> visible = renderer.visible_buffer().download<std::uint32_t>(4);
  EXPECT_GT(tiles[0], 0u);
  EXPECT_EQ(tiles[1], 0u);
  EXPECT_EQ(tiles[2], 0u);
  EXPECT_EQ(tiles[3], 0u);
  EXPECT_EQ(visible, (std::vector<std::uint32_t>{1, 1, 0, 0}));
  const auto proj = splat::project_all_reference(scene, k, Pose{});
  EXPECT_EQ(proj[1].cull, splat::Cull::transparent);
  for (int g = 0; g < 4; ++g)
    EXPECT_EQ(visible[g] == 1u, proj[g].cull == splat::Cull::none || proj[g].cull == splat::Cull::transparent) << g;
}

// Over 4096 tiles the keys take two words (render::tile_keys); the same bar as above.
TEST_F(Render, WideKeysBeyond4096Tiles) {
  const int w = 1040, h = 1040;  // 65 x 65 tiles
  ASSERT_EQ(render::tile_keys(65 * 65).words, 2u);
  splat::RandomSceneOptions o;
  o.tan_half_x = o.tan_half_y = 0.6;
  splat::GaussianModel scene = splat::random_scene(11, 400, 1, o);
  const Intrinsics k = camera_for(w, h);
  const splat::RenderResult ref = splat::render_reference(scene, k, o.camera);
  render::DeviceModel model(ctx());
  render::Renderer renderer(ctx());
  model.upload(scene);
  const render::RenderedImage got = renderer.render(model, k, o.camera);
  EXPECT_GE(psnr(got.rgb, ref.rgb), 45.0);
  EXPECT_GE(psnr(got.alpha, ref.alpha), 45.0);
}

// 2^18 Gaussians that each cover all 129 x 128 tiles of the frame: 4.3e9 tile
// intersections, past 32 bits. A clear error, not a wrapped count (which would size the
// key buffers for a few million and write past them), and the renderer stays usable.
TEST_F(Render, IntersectionsPast32BitsAreRefused) {
  const std::size_t n = std::size_t(1) << 18;
  splat::GaussianModel m;
  m.resize(n);
  for (std::size_t g = 0; g < n; ++g) {
    m.positions[3 * g] = 1e-4f * float(g % 97);
    m.positions[3 * g + 2] = 3.0f + 1e-6f * float(g);
    for (int c = 0; c < 3; ++c) m.log_scales[3 * g + c] = std::log(5.0f);
    m.rotations[4 * g] = 1;
    m.opacity_logits[g] = 4;
  }
  render::DeviceModel model(ctx());
  model.upload(m);
  render::Renderer renderer(ctx());
  try {
    renderer.render(model, camera_for(2064, 2048), Pose{});
    ADD_FAILURE() << "rendered " << renderer.last_stats().intersections << " intersections";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("tile intersections"), std::string::npos) << e.what();
  }
  splat::RandomSceneOptions o;
  model.upload(splat::random_scene(3, 300, 0, o));
  const render::RenderedImage img = renderer.render(model, camera_for(32, 32), o.camera);
  EXPECT_GT(renderer.last_stats().intersections, 0u);
  EXPECT_EQ(img.rgb.width, 32);
}

// `splatpose render` on a .ply written by our writer: PNGs named after file_path, equal
// to the reference up to 8-bit rounding; a malformed .ply is a one-line error.
TEST(RenderCli, RendersEveryFrameOfTransforms) {
  namespace fs = std::filesystem;
  fs::path dir = testkit::temp_dir("render");
  splat::RandomSceneOptions o;
  Pose cam;
  cam.t = Eigen::Vector3d(0, 0, 0);
  o.camera = cam;
  splat::GaussianModel scene = splat::random_scene(11, 2000, 3, o);
  splat::write_ply(dir / "scene.ply", scene);
  Transforms tf;
  tf.camera_angle_x = 1.0;
  tf.width = 48;
  tf.height = 36;
  Pose moved = cam;
  moved.t = Eigen::Vector3d(0.1, -0.05, 0.2);
  tf.frames.push_back({"./test/a", blender_c2w_from_pose(cam)});
  tf.frames.push_back({"b.png", blender_c2w_from_pose(moved)});
  write_transforms(dir / "transforms.json", tf);
  // A frame of an earlier run killed mid-write: swept, not left beside the new frames.
  fs::create_directories(dir / "out" / "test");
  std::ofstream(dir / "out" / "test" / ("a.tmp-" + std::to_string(testkit::dead_pid()) + ".png")) << "";
  auto r = testkit::run_cli({"render", "--model", (dir / "scene.ply").string(), "--transforms",
                             (dir / "transforms.json").string(), "--out", (dir / "out").string()});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  // Each frame under its file_path, folders kept ("./test/a" -> test/a.png).
  EXPECT_EQ(testkit::list_files(dir / "out"), (std::vector<std::string>{"b.png", "test/a.png"}));
  const Intrinsics k = Intrinsics::from_fov_x(1.0, 48, 36);
  int i = 0;
  for (const char* name : {"test/a.png", "b.png"}) {
    Image got = read_image(dir / "out" / name);
    Image ref = splat::render_reference(scene, k, tf.frames[i++].pose()).rgb;
    float worst = 0;
    for (std::size_t j = 0; j < ref.pixels.size(); ++j)
      worst = std::max(worst, std::abs(got.pixels[j] - std::clamp(ref.pixels[j], 0.0f, 1.0f)));
    EXPECT_LE(worst, 0.5f / 255.0f + 1e-4f) << name;
  }

  std::string ply = read_text_file(dir / "scene.ply");
  std::ofstream(dir / "bad.ply", std::ios::binary) << ply.substr(0, ply.size() / 3);
  auto bad = testkit::run_cli({"render", "--model", (dir / "bad.ply").string(), "--transforms",
                               (dir / "transforms.json").string(), "--out", (dir / "bad-out").string()});
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.output.find("bad.ply"), std::string::npos) << bad.output;
  EXPECT_EQ(std::count(bad.output.begin(), bad.output.end(), '\n'), 1) << bad.output;
  EXPECT_FALSE(fs::exists(dir / "bad-out"));

  // A disk that fills up (a file-size limit fails writes the same way): a one-line error
  // naming the frame, exit 1, and no empty or partial frame under a final name.
  testkit::CliResult full;
  {
    testkit::FileSizeLimit limit(1024);
    full = testkit::run_cli({"render", "--model", (dir / "scene.ply").string(), "--transforms",
                             (dir / "transforms.json").string(), "--out", (dir / "full-out").string()});
  }
  EXPECT_EQ(full.exit_code, 1) << full.output;
  EXPECT_NE(full.output.find("a.png"), std::string::npos) << full.output;
  EXPECT_NE(full.output.find("write failed"), std::string::npos) << full.output;
  EXPECT_TRUE(testkit::list_files(dir / "full-out").empty());
}

}  // namespace
