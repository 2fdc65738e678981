// Synthetic MAD-Sim-style objects: determinism, layout, masks, defect sizes.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iterator>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/madsim.hpp"
#include "engine/dataset/transforms.hpp"
#include "assets/synth/object.hpp"
#include "assets/synth/plan.hpp"
#include "assets/synth/render.hpp"
#include "assets/synth/synth.hpp"
#include "assets/synth/visibility.hpp"
#include "testkit/testkit.hpp"

namespace fs = std::filesystem;
using namespace splatpose;
using namespace splatpose::synth;

namespace {

SynthOptions small_options(const fs::path& out, std::uint64_t seed) {
  SynthOptions o;
  o.out = out;
  o.seed = seed;
  o.size = 48;
  o.views = 6;
  o.queries = 2;
  return o;
}

// Relative path -> file bytes, for every file below dir.
std::map<std::string, std::string> read_tree(const fs::path& dir) {
  std::map<std::string, std::string> files;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    std::ifstream in(e.path(), std::ios::binary);
    files[fs::relative(e.path(), dir).generic_string()] =
        std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  return files;
}

int to_byte(float v) { return int(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f)); }

// Nearest primitive along a ray by testing every primitive (no BVH): an independent path.
bool brute_nearest(const std::vector<Primitive>& prims, const Ray& r, Hit& best) {
  bool found = false;
  for (size_t i = 0; i < prims.size(); ++i) {
    Hit h;
    if (intersect_primitive(prims[i], r, 0.0f, best.t, h)) {
      best = h;
      best.prim = int(i);
      found = true;
    }
  }
  return found;
}

// Whether the defect alone changes what the ray sees: burrs in front of the good surface,
// the front-most good part removed, or the front-most good surface point stained.
bool defect_in_front(const LegoObject& obj, const Defect& d, const Ray& r) {
  Hit good;
  const bool hit = brute_nearest(obj.scene.prims(), r, good);
  if (d.type == "Burrs") {
    Hit burr;
    burr.t = hit ? good.t : 1e30f;
    return brute_nearest(d.burrs, r, burr);
  }
  if (!hit) return false;
  if (d.type == "Missing") return d.removed[obj.scene.prims()[good.prim].part] != 0;
  const Vec3 p = r.o + r.d * good.t;
  for (const Stain& s : d.stains)
    if (stain_contains(s, p)) return true;
  return false;
}

double polar_deg(const Eigen::Vector3d& c) { return std::acos(std::clamp(c.normalized().z(), -1.0, 1.0)) * 180 / M_PI; }

}  // namespace

TEST(SynthOptions, RejectsBadOptions) {
  const fs::path dir = testkit::temp_dir("out");
  auto expect_error = [&](SynthOptions o, const std::string& fragment) {
    try {
      generate_object(o);
      ADD_FAILURE() << "no error for " << fragment;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
  };
  SynthOptions o = small_options(dir, 1);
  o.size = 15;
  expect_error(o, "--size");
  o = small_options(dir, 1);
  o.views = 0;
  expect_error(o, "--views");
  o.views = 211;
  expect_error(o, "--views");
  o = small_options(dir, 1);
  o.queries = -1;
  expect_error(o, "--queries");
  o = small_options(dir, 1);
  o.preset = "huge";
  expect_error(o, "unknown preset 'huge'");
  o = small_options(dir, 1);
  o.shape = "dragon";
  expect_error(o, "unknown shape 'dragon'");
  EXPECT_TRUE(fs::is_empty(dir)) << "a rejected run wrote files";

  // A folder that holds something else is never replaced.
  write_text_atomically(dir / "notes.txt", "keep me");
  expect_error(small_options(dir, 1), "not empty");
  EXPECT_EQ(read_text_file(dir / "notes.txt"), "keep me");
  EXPECT_EQ(testkit::list_files(dir), std::vector<std::string>{"notes.txt"});
  for (const auto& e : fs::directory_iterator(dir.parent_path()))
    EXPECT_EQ(e.path().filename().string().find(".synth-tmp-"), std::string::npos) << e.path();
}

TEST(SynthDeterminism, SameSeedSameBytesWhateverTheThreadCount) {
  const fs::path a = testkit::temp_dir("a"), b = testkit::temp_dir("b");
  SynthOptions o = small_options(a, 3);
  o.threads = 1;
  const SynthSummary sa = generate_object(o);
  o.out = b;
  o.threads = 3;
  generate_object(o);
  const auto ta = read_tree(a), tb = read_tree(b);
  ASSERT_EQ(ta.size(), size_t(1 + 6 + 8 + 6 + 1 + 1 + 1));  // transforms, refs, queries, masks, poses, sheet, synth.json
  ASSERT_EQ(ta.size(), tb.size());
  for (const auto& [name, bytes] : ta) {
    ASSERT_TRUE(tb.count(name)) << name;
    EXPECT_TRUE(tb.at(name) == bytes) << name << " differs between 1 and 3 threads";
  }
  // Regenerating into an earlier output replaces it with the same bytes.
  o.out = a;
  o.threads = 2;
  generate_object(o);
  EXPECT_TRUE(read_tree(a) == ta);
  EXPECT_EQ(sa.references, 6);
  EXPECT_EQ(sa.queries, 8);
}

TEST(SynthDeterminism, OtherSeedOtherObject) {
  const fs::path a = testkit::temp_dir("a"), b = testkit::temp_dir("b");
  const SynthSummary sa = generate_object(small_options(a, 3));
  const SynthSummary sb = generate_object(small_options(b, 4));
  const Image ia = read_image(a / "train/good/2.png"), ib = read_image(b / "train/good/2.png");
  ASSERT_EQ(ia.pixels.size(), ib.pixels.size());
  int differing = 0;
  for (int y = 0; y < ia.height; ++y)
    for (int x = 0; x < ia.width; ++x) {
      float d = 0;
      for (int c = 0; c < 3; ++c) d = std::max(d, std::fabs(ia.at(x, y, c) - ib.at(x, y, c)));
      differing += d > 0.1f;
    }
  EXPECT_GT(differing, ia.width * ia.height / 20) << "the two seeds look alike";
  const LegoObject oa = build_object(3), ob = build_object(4);
  EXPECT_TRUE(oa.parts.size() != ob.parts.size() || oa.shape != ob.shape || oa.scene.prims().size() != ob.scene.prims().size());
  EXPECT_EQ(sa.parts, int(oa.parts.size()));
  EXPECT_EQ(sb.shape, ob.shape);
}

// --specular scales the highlights only: a highlight adds light, so every pixel of the
// matte object is at most as bright as the glossy one, somewhere darker, and where no
// highlight falls the very same (44 % of the object's pixels in these six views: two
// lights, shininess 40); a change that darkened the albedo too would leave none.
TEST(SynthOptions, SpecularScaleChangesOnlyTheHighlights) {
  const fs::path glossy = testkit::temp_dir("glossy"), matte = testkit::temp_dir("matte");
  SynthOptions o = small_options(glossy, 3);
  o.queries = 0;
  generate_object(o);
  o.out = matte;
  o.specular = 0;
  generate_object(o);
  int darker = 0, object_pixels = 0, same = 0;
  for (int k = 0; k < 6; ++k) {
    const std::string name = "train/good/" + std::to_string(k) + ".png";
    const Image g = read_image(glossy / name), m = read_image(matte / name);
    ASSERT_EQ(g.pixels.size(), m.pixels.size()) << name;
    for (int y = 0; y < g.height; ++y)
      for (int x = 0; x < g.width; ++x) {
        bool background = true, equal = true;
        for (int c = 0; c < 3; ++c) {
          ASSERT_LE(m.at(x, y, c), g.at(x, y, c)) << name << " at " << x << "," << y;
          darker += m.at(x, y, c) < g.at(x, y, c) - 0.05f;
          background = background && g.at(x, y, c) == 1.0f;
          equal = equal && m.at(x, y, c) == g.at(x, y, c);
        }
        if (!background) {
          ++object_pixels;
          same += equal;
        }
      }
  }
  EXPECT_GT(darker, 20) << "no highlight was removed";
  EXPECT_GT(same, object_pixels / 3) << "more than the highlights changed";
  std::ifstream meta(matte / "synth.json");
  EXPECT_EQ(nlohmann::json::parse(meta)["specular"].get<float>(), 0.0f);
}

TEST(SynthObjects, PartsColoursAndSizeForEveryShape) {
  std::set<std::string> random_shapes;
  for (std::uint64_t seed = 0; seed < 12; ++seed) {
    random_shapes.insert(build_object(seed).shape);
    for (const std::string& shape : synth_shapes()) {
      const LegoObject o = build_object(seed, shape);
      SCOPED_TRACE(shape + " seed " + std::to_string(seed));
      EXPECT_EQ(o.shape, shape);
      EXPECT_GE(o.parts.size(), 20u);
      EXPECT_LE(o.parts.size(), 80u);
      EXPECT_GE(o.palette.size(), 3u);
      EXPECT_LE(o.palette.size(), 6u);
      // Corners of each primitive's local bounding box bound its solid.
      float radius = 0;
      std::set<size_t> colours;
      for (const Primitive& p : o.scene.prims()) {
        const Aabb& b = p.local_bounds;
        for (int i = 0; i < 8; ++i) {
          const Vec3 corner{(i & 1) ? b.hi.x : b.lo.x, (i & 2) ? b.hi.y : b.lo.y, (i & 4) ? b.hi.z : b.lo.z};
          radius = std::max(radius, length(p.origin + p.dir_to_world(corner)));
        }
        for (size_t k = 0; k < o.palette.size(); ++k)
          if (length(p.albedo - o.palette[k]) < 1e-6f) colours.insert(k);
      }
      EXPECT_LE(radius, 1.0001f);
      EXPECT_GE(radius, 0.9f);
      EXPECT_EQ(colours.size(), o.palette.size()) << "every palette colour is used";
      EXPECT_GE(std::count_if(o.parts.begin(), o.parts.end(), [](const Part& p) { return p.removable; }), 5);
      EXPECT_TRUE(o.rig_radius == 3.0 || o.rig_radius == 3.5 || o.rig_radius == 4.0);
    }
  }
  EXPECT_GE(random_shapes.size(), 3u);
  EXPECT_THROW(build_object(0, "dragon"), Error);
}

TEST(SynthRig, ViewSelectionSpreadsOverTheRig) {
  EXPECT_EQ(select_rig_views(210).size(), 210u);
  const std::vector<int> v = select_rig_views(40);
  ASSERT_EQ(v.size(), 40u);
  EXPECT_TRUE(std::is_sorted(v.begin(), v.end()));
  EXPECT_EQ(std::set<int>(v.begin(), v.end()).size(), 40u);
  // Evenly spread: every rig view lies near a chosen one (the first 40 indices would
  // leave the lower rings ~130 degrees away).
  auto covering_deg = [](const std::vector<int>& chosen) {
    double worst = 0;
    for (int i = 0; i < kRigViews; ++i) {
      double best = M_PI;
      for (int j : chosen) best = std::min(best, std::acos(std::clamp(rig_centre(i, 1).dot(rig_centre(j, 1)), -1.0, 1.0)));
      worst = std::max(worst, best);
    }
    return worst * 180 / M_PI;
  };
  EXPECT_LT(covering_deg(v), 26.0);
  EXPECT_LT(covering_deg(select_rig_views(20)), 36.0);
  std::vector<int> first40(40);
  for (int i = 0; i < 40; ++i) first40[i] = i;
  EXPECT_GT(covering_deg(first40), 90.0);
  // Rig geometry: 14 rings from 5 to 175 degrees, azimuths 22.86 degrees apart.
  EXPECT_NEAR(polar_deg(rig_centre(0, 3)), 5.0, 1e-9);
  EXPECT_NEAR(polar_deg(rig_centre(209, 3)), 175.0, 1e-9);
  const Eigen::Vector3d a = rig_centre(15, 1), b = rig_centre(16, 1);
  EXPECT_NEAR(std::atan2(b.y(), b.x()) - std::atan2(a.y(), a.x()), 320.0 / 14 * M_PI / 180, 1e-9);
}

// The hemisphere rig: references and queries all from above (polar 5-85 degrees), still
// looking at the origin, queries off the rig.
TEST(SynthRig, HemisphereRigSeesThePartFromAbove) {
  const fs::path dir = testkit::temp_dir("hemisphere");
  SynthOptions o = small_options(dir, 8);
  o.size = 48;
  o.views = 20;
  o.rig = "hemisphere";
  const SynthSummary s = generate_object(o);
  const MadSimObject obj = open_madsim(dir);
  ASSERT_EQ(obj.references.size(), 20u);
  double highest = 0;
  for (const ReferenceView& v : obj.references) {
    const Eigen::Vector3d c = v.cam_from_world.center();
    EXPECT_NEAR(c.norm(), s.rig_radius, 1e-6) << v.name;
    EXPECT_GE(polar_deg(c), 5.0 - 1e-6) << v.name;
    EXPECT_LE(polar_deg(c), 85.0 + 1e-6) << v.name;
    highest = std::max(highest, polar_deg(c));
    EXPECT_NEAR(v.cam_from_world.t.x() / v.cam_from_world.t.z(), 0.0, 1e-9) << "looks at the origin";
  }
  EXPECT_GT(highest, 70.0) << "the views spread down to the equator";
  const Transforms poses = read_transforms(dir / "ground_truth/query_poses.json");
  ASSERT_EQ(poses.frames.size(), 8u);
  const RigSpan span = rig_span("hemisphere");
  for (const auto& f : poses.frames) {
    const Eigen::Vector3d c = f.pose().center();
    EXPECT_GE(polar_deg(c), 5.0 - 1e-6) << f.file_path;
    EXPECT_LE(polar_deg(c), 85.0 + 1e-6) << f.file_path;
    double nearest = 180;
    for (int i = 0; i < kRigViews; ++i)
      nearest = std::min(nearest,
                         std::acos(std::clamp(c.normalized().dot(rig_centre(i, 1, span)), -1.0, 1.0)) * 180 / M_PI);
    EXPECT_GE(nearest, 2.0) << f.file_path << " sits on the rig";
  }
  EXPECT_THROW(rig_span("dome"), Error);
}

TEST(SynthLayout, LoadsThroughTheDatasetReader) {
  const fs::path dir = testkit::temp_dir("obj");
  SynthOptions o = small_options(dir, 8);
  o.size = 64;
  o.views = 9;
  const SynthSummary s = generate_object(o);
  const MadSimObject obj = open_madsim(dir);
  ASSERT_EQ(obj.references.size(), 9u);
  ASSERT_EQ(obj.queries.size(), 8u);
  EXPECT_EQ(obj.file_width, 64);
  EXPECT_NEAR(obj.intrinsics.fx, 1111.111 * 64 / 800, 1e-3);
  EXPECT_NEAR(obj.intrinsics.cx, 32.0, 1e-9);
  EXPECT_EQ(s.contact_sheet, fs::absolute(dir).lexically_normal() / "contact_sheet.png");
  const Image sheet = read_image(dir / "contact_sheet.png");
  EXPECT_EQ(sheet.width, 4 + 8 * (64 + 4));
  EXPECT_EQ(sheet.height, 4 + 5 * (64 + 4));

  for (const ReferenceView& v : obj.references) {
    const Eigen::Vector3d c = v.cam_from_world.center();
    EXPECT_TRUE(std::fabs(c.norm() - s.rig_radius) < 1e-6) << v.name;
    EXPECT_GE(polar_deg(c), 5.0 - 1e-6);
    EXPECT_LE(polar_deg(c), 175.0 + 1e-6);
    // Looks at the origin, no roll: the origin projects to the principal point and the
    // camera's x axis is horizontal.
    const Eigen::Vector3d origin_cam = v.cam_from_world.t;
    EXPECT_NEAR(origin_cam.x() / origin_cam.z(), 0.0, 1e-9);
    EXPECT_NEAR(origin_cam.y() / origin_cam.z(), 0.0, 1e-9);
    EXPECT_NEAR(v.cam_from_world.R.row(0).z(), 0.0, 1e-9);
    const Image rgb = load_rgb(obj, v.image_path);
    EXPECT_EQ(rgb.at(0, 0, 0), 1.0f) << "white background";
  }

  const Transforms poses = read_transforms(dir / "ground_truth/query_poses.json");
  ASSERT_EQ(poses.frames.size(), obj.queries.size());
  std::map<std::string, Pose> by_name;
  for (const auto& f : poses.frames) by_name[f.file_path] = f.pose();
  std::map<std::string, int> per_type;
  for (const QueryImage& q : obj.queries) {
    ++per_type[q.type];
    ASSERT_TRUE(by_name.count(q.name)) << q.name;
    const Pose& p = by_name[q.name];
    const Eigen::Vector3d c = p.center();
    EXPECT_GE(c.norm(), 3.0 - 1e-9);
    EXPECT_LE(c.norm(), 4.0 + 1e-9);
    EXPECT_LE(std::asin(std::fabs(p.R.row(0).z())) * 180 / M_PI, 8.5) << "roll is small";
    double nearest = 180;
    for (int i = 0; i < kRigViews; ++i)
      nearest = std::min(nearest, std::acos(std::clamp(c.normalized().dot(rig_centre(i, 1)), -1.0, 1.0)) * 180 / M_PI);
    EXPECT_GE(nearest, 2.0) << q.name << " sits on the rig";
    const Image mask = load_mask(obj, q);
    int on = 0;
    for (float m : mask.pixels) on += m > 0;
    if (q.type == "good") {
      EXPECT_FALSE(q.mask_path.has_value());
      EXPECT_EQ(on, 0);
    } else {
      ASSERT_TRUE(q.mask_path.has_value()) << q.name;
      EXPECT_GT(on, 0) << q.name;
      const Image raw = read_image(*q.mask_path);
      EXPECT_EQ(raw.channels, 1);
      for (float m : raw.pixels) ASSERT_TRUE(m == 0.0f || m == 1.0f) << "mask values are 0 or 255";
    }
  }
  EXPECT_EQ(per_type, (std::map<std::string, int>{{"Burrs", 2}, {"Missing", 2}, {"Stains", 2}, {"good", 2}}));
}

// Each mask against an independent rendering of the defect alone (brute-force ray tests,
// no BVH), and each defective query against the good render at its pose.
TEST(SynthMasks, MatchTheDefectRenderedAlone) {
  const fs::path dir = testkit::temp_dir("obj");
  SynthOptions o = small_options(dir, 21);
  o.size = 64;
  o.views = 1;
  const SynthSummary s = generate_object(o);
  const MadSimObject obj = open_madsim(dir);
  const LegoObject object = build_object(21);
  ASSERT_EQ(int(object.parts.size()), s.parts);
  const Transforms poses = read_transforms(dir / "ground_truth/query_poses.json");
  std::map<std::string, int> attempts;
  for (const DefectRecord& d : s.defects) attempts[d.name] = d.attempts;

  int checked = 0;
  for (const QueryImage& q : obj.queries) {
    if (q.type == "good") continue;
    SCOPED_TRACE(q.name);
    const int n = std::stoi(fs::path(q.name).stem().string());
    ASSERT_TRUE(attempts.count(q.name));
    const QueryPlan plan = draw_query(object, 21, q.type, n, attempts[q.name] - 1, 64);
    // The plan is the one the file was made from: same pose as recorded.
    const auto frame = std::find_if(poses.frames.begin(), poses.frames.end(),
                                    [&](const TransformsFrame& f) { return f.file_path == q.name; });
    ASSERT_NE(frame, poses.frames.end());
    EXPECT_LT((frame->pose().matrix() - plan.view.pose.matrix()).norm(), 1e-9);

    const Image mask = load_mask(obj, q);
    const Image query = read_image(q.image_path);
    const Image good = render_view(object, plan.view).rgb;
    int mask_pixels = 0, centre_hits = 0, differing_inside = 0;
    for (int y = 0; y < 64; ++y)
      for (int x = 0; x < 64; ++x) {
        const bool m = mask.at(x, y, 0) > 0;
        mask_pixels += m;
        // Defect in front at the pixel centre => masked.
        if (defect_in_front(object, plan.defect, camera_ray(plan.view, x + 0.5, y + 0.5))) {
          ++centre_hits;
          EXPECT_TRUE(m) << "pixel " << x << "," << y << " shows the defect but is not masked";
        }
        if (m) {
          // Masked => the defect is in front somewhere in the pixel (15 x 15 probe).
          bool any = false;
          for (int j = 0; j < 15 && !any; ++j)
            for (int i = 0; i < 15 && !any; ++i)
              any = defect_in_front(object, plan.defect, camera_ray(plan.view, x + (i + 0.5) / 15, y + (j + 0.5) / 15));
          EXPECT_TRUE(any) << "pixel " << x << "," << y << " is masked but the defect is not there";
        }
        // Outside the mask the query is the good render, byte for byte.
        bool same = true;
        for (int c = 0; c < 3; ++c) same &= to_byte(query.at(x, y, c)) == to_byte(good.at(x, y, c));
        if (!m) {
          EXPECT_TRUE(same) << "pixel " << x << "," << y << " differs from the good render outside the mask";
        }
        differing_inside += m && !same;
      }
    EXPECT_GT(centre_hits, 0);
    EXPECT_GE(mask_pixels, centre_hits);
    EXPECT_GT(differing_inside, mask_pixels / 2) << "the defect is visible where it is masked";
    ++checked;
  }
  EXPECT_EQ(checked, 6);
}

TEST(SynthStats, DefectSizesLikeMadSim) {
  const fs::path dir = testkit::temp_dir("obj");
  SynthOptions o = small_options(dir, 5);
  o.size = 128;
  o.views = 1;
  o.queries = 10;
  const SynthSummary s = generate_object(o);
  const MadSimObject obj = open_madsim(dir);
  std::vector<double> fractions;
  std::map<std::string, std::vector<double>> by_type;
  for (const QueryImage& q : obj.queries) {
    if (q.type == "good") continue;
    const Image mask = load_mask(obj, q);
    double on = 0;
    for (float m : mask.pixels) on += m > 0;
    const double f = on / mask.pixels.size();
    fractions.push_back(f);
    by_type[q.type].push_back(f);
    EXPECT_GT(f, 0.0) << q.name;
    EXPECT_LE(f, 0.03) << q.name;
  }
  ASSERT_EQ(fractions.size(), 30u);
  ASSERT_EQ(s.defects.size(), 30u);
  std::sort(fractions.begin(), fractions.end());
  const double median = (fractions[14] + fractions[15]) / 2;
  EXPECT_GE(median, 0.001);
  EXPECT_LE(median, 0.01);
  for (auto& [type, f] : by_type) {
    std::sort(f.begin(), f.end());
    EXPECT_GE(f[f.size() / 2], 0.0007) << type;
    EXPECT_LE(f[f.size() / 2], 0.012) << type;
  }
  RecordProperty("median_defect_fraction", std::to_string(median));
}

TEST(SynthPresets, TinyIsTheDefault) {
  const fs::path dir = testkit::temp_dir("obj");
  SynthOptions o;
  o.out = dir;
  o.seed = 2;
  const SynthSummary s = generate_object(o);
  const MadSimObject obj = open_madsim(dir);
  EXPECT_EQ(obj.file_width, 96);
  EXPECT_EQ(obj.references.size(), 40u);
  EXPECT_EQ(obj.queries.size(), 32u);
  EXPECT_EQ(s.size, 96);
  EXPECT_EQ(synth_presets(), (std::vector<std::string>{"tiny", "madsim"}));
}

// Pairs and values from Sharma, Wu and Dalal (2005), "The CIEDE2000 color-difference
// formula: implementation notes, supplementary test data", Table 1: hue wrap-around,
// the neutral axis and the blue region's rotation term among them.
TEST(SynthVisibility, Ciede2000MatchesThePublishedTestPairs) {
  struct Pair {
    Lab x, y;
    double de;
  };
  const Pair pairs[] = {
      {{50.0, 2.6772, -79.7751}, {50.0, 0.0, -82.7485}, 2.0425},
      {{50.0, 3.1571, -77.2803}, {50.0, 0.0, -82.7485}, 2.8615},
      {{50.0, 2.8361, -74.0200}, {50.0, 0.0, -82.7485}, 3.4412},
      {{50.0, 0.0, 0.0}, {50.0, -1.0, 2.0}, 2.3669},
      {{50.0, -1.0, 2.0}, {50.0, 0.0, 0.0}, 2.3669},
      {{50.0, 2.5, 0.0}, {73.0, 25.0, -18.0}, 27.1492},
      {{50.0, 2.5, 0.0}, {61.0, -5.0, 29.0}, 22.8977},
      {{50.0, 2.5, 0.0}, {56.0, -27.0, -3.0}, 31.9030},
      {{50.0, 2.5, 0.0}, {58.0, 24.0, 15.0}, 19.4535},
      {{60.2574, -34.0099, 36.2677}, {60.4626, -34.1751, 39.4387}, 1.2644},
  };
  for (const Pair& p : pairs) {
    EXPECT_NEAR(ciede2000(p.x, p.y), p.de, 1e-4) << p.x.L << " " << p.x.a << " " << p.x.b;
    EXPECT_NEAR(ciede2000(p.y, p.x), p.de, 1e-4) << "symmetric";
  }
  EXPECT_EQ(ciede2000({40, 10, -5}, {40, 10, -5}), 0.0);
}

TEST(SynthVisibility, SrgbToLabKnownColours) {
  const Lab white = srgb_to_lab(1, 1, 1), black = srgb_to_lab(0, 0, 0), red = srgb_to_lab(1, 0, 0);
  EXPECT_NEAR(white.L, 100.0, 1e-3);
  EXPECT_NEAR(white.a, 0.0, 1e-3);
  EXPECT_NEAR(white.b, 0.0, 1e-3);
  EXPECT_NEAR(black.L, 0.0, 1e-9);
  // sRGB red, D65: L 53.24, a 80.09, b 67.20 (CIE 15 with the IEC 61966-2-1 matrix).
  EXPECT_NEAR(red.L, 53.24, 0.02);
  EXPECT_NEAR(red.a, 80.09, 0.05);
  EXPECT_NEAR(red.b, 67.20, 0.05);
  // Mean over a mask: only the masked pixels count.
  Image a(2, 1, 3, 0.5f), b(2, 1, 3, 0.5f), mask(2, 1, 1, 0.0f);
  b.at(0, 0, 0) = 0.6f;
  b.at(1, 0, 2) = 0.9f;
  mask.at(0, 0, 0) = 1;
  EXPECT_NEAR(mean_ciede2000(a, b, mask), ciede2000(srgb_to_lab(0.5, 0.5, 0.5), srgb_to_lab(double(0.6f), 0.5, 0.5)), 1e-12);
  EXPECT_EQ(mean_ciede2000(a, b, Image(2, 1, 1, 0.0f)), 0.0);
  EXPECT_THROW(mean_ciede2000(a, Image(1, 1, 3), mask), Error);
}

// --clean-twins: each query without its defect, at its pose; the defect's pixels (and only
// those) differ, and every defect is visible against its twin.
TEST(SynthVisibility, CleanTwinsDifferOnlyUnderTheMask) {
  const fs::path dir = testkit::temp_dir("twins");
  SynthOptions o = small_options(dir, 5);
  o.size = 64;
  o.clean_twins = true;
  const SynthSummary summary = generate_object(o);
  const MadSimObject obj = open_madsim(dir);
  for (const QueryImage& q : obj.queries) {
    const fs::path twin = dir / "ground_truth/clean" / fs::path(q.name).lexically_relative("test");
    ASSERT_TRUE(fs::exists(twin)) << twin;
    const Image image = read_image(q.image_path), clean = read_image(twin);
    ASSERT_EQ(image.pixels.size(), clean.pixels.size());
    const Image mask = q.mask_path ? read_image(*q.mask_path) : Image(image.width, image.height, 1, 0.0f);
    int outside = 0, inside = 0;
    for (int y = 0; y < image.height; ++y)
      for (int x = 0; x < image.width; ++x) {
        bool differs = false;
        for (int c = 0; c < image.channels; ++c) differs |= image.at(x, y, c) != clean.at(x, y, c);
        (mask.at(x, y, 0) > 0 ? inside : outside) += differs;
      }
    EXPECT_EQ(outside, 0) << q.name;
    if (q.type == "good") EXPECT_EQ(inside, 0) << q.name;
    else EXPECT_GT(inside, 0) << q.name;
  }
  for (const DefectRecord& d : summary.defects) EXPECT_GE(d.visibility, kMinDefectVisibility) << d.name;
  // Without the flag, no clean folder.
  const fs::path plain = testkit::temp_dir("no_twins");
  generate_object(small_options(plain, 5));
  EXPECT_FALSE(fs::exists(plain / "ground_truth/clean"));
}
