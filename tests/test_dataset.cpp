// Dataset I/O: camera conventions, transforms.json, the MAD-Sim layout, and bad input.
#include <unistd.h>

#include <OpenImageIO/imageio.h>

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <sstream>
#include <tuple>
#include <set>
#include <nlohmann/json.hpp>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/dataset/colmap_model.hpp"
#include "engine/dataset/distortion.hpp"
#include "engine/dataset/image.hpp"
#include "engine/dataset/madsim.hpp"
#include "engine/dataset/transforms.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;
namespace fs = std::filesystem;

namespace {

Eigen::Matrix4d look_at_origin_c2w(const Eigen::Vector3d& eye) {
  // Blender camera: looks down -z, y up; world up is +z.
  Eigen::Vector3d back = eye.normalized();
  Eigen::Vector3d right = Eigen::Vector3d::UnitZ().cross(back);
  if (right.norm() < 1e-9) right = Eigen::Vector3d::UnitX();
  right.normalize();
  Eigen::Vector3d up = back.cross(right);
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 1>(0, 0) = right;
  m.block<3, 1>(0, 1) = up;
  m.block<3, 1>(0, 2) = back;
  m.block<3, 1>(0, 3) = eye;
  return m;
}

// A 3-view object with 2 queries (one good, one Burrs with mask).
fs::path write_object(const fs::path& root, int size = 32) {
  Transforms t;
  t.camera_angle_x = 0.6911;
  for (int i = 0; i < 3; ++i) {
    double az = i * 2.0;
    t.frames.push_back({"train/good/" + std::to_string(i), look_at_origin_c2w({4 * std::cos(az), 4 * std::sin(az), 1.0})});
    write_png(root / "train/good" / (std::to_string(i) + ".png"), Image(size, size, 3, 0.5f));
  }
  write_transforms(root / "transforms.json", t);
  write_png(root / "test/good/0.png", Image(size, size, 3, 0.9f));
  write_png(root / "test/Burrs/0.png", Image(size, size, 3, 0.1f));
  Image mask(size, size, 1, 0.0f);
  mask.at(3, 4, 0) = 1.0f;
  write_png(root / "ground_truth/Burrs/0_mask.png", mask);
  return root;
}

void expect_error_naming(const std::function<void()>& f, const std::string& file, const std::string& problem) {
  try {
    f();
    ADD_FAILURE() << "expected an error about " << file;
  } catch (const Error& e) {
    std::string what = e.what();
    EXPECT_NE(what.find(file), std::string::npos) << what;
    EXPECT_NE(what.find(problem), std::string::npos) << what;
    EXPECT_EQ(what.find('\n'), std::string::npos) << "one line: " << what;
  }
}

TEST(Camera, BlenderToOpenCvConvention) {
  const Eigen::Vector3d eye(0, -4, 0);  // on -y, looking at the origin, world z up
  Pose p = pose_from_blender_c2w(look_at_origin_c2w(eye));
  EXPECT_NEAR((p.center() - eye).norm(), 0, 1e-12);
  Eigen::Vector3d origin = p.R * Eigen::Vector3d::Zero() + p.t;
  EXPECT_NEAR(origin.z(), 4.0, 1e-12) << "origin in front of the camera at depth 4";
  EXPECT_NEAR(origin.x(), 0, 1e-12);
  // World up (+z) appears towards the top of the image: negative OpenCV y.
  Eigen::Vector3d up = p.R * Eigen::Vector3d(0, 0, 1) + p.t;
  EXPECT_LT(up.y(), 0);
  // World +x is to the camera's right (camera on -y looking +y).
  Eigen::Vector3d right = p.R * Eigen::Vector3d(1, 0, 0) + p.t;
  EXPECT_GT(right.x(), 0);
  EXPECT_NEAR((blender_c2w_from_pose(p) - look_at_origin_c2w(eye)).norm(), 0, 1e-12);
}

// Hand-computed: a camera 4 units from the origin, the estimate 0.1 units beside it and
// turned 3 deg about its optical axis.
TEST(Camera, PoseErrorsInDegreesAndPercentOfTheDistance) {
  const Pose truth = pose_from_blender_c2w(look_at_origin_c2w(Eigen::Vector3d(0, -4, 0)));
  Pose estimate;
  estimate.R = Eigen::AngleAxisd(3 * M_PI / 180, Eigen::Vector3d::UnitZ()).toRotationMatrix() * truth.R;
  estimate.t = -estimate.R * (truth.center() + Eigen::Vector3d(0.1, 0, 0));
  EXPECT_NEAR(rotation_error_deg(estimate, truth), 3.0, 1e-9);
  EXPECT_NEAR(centre_error_pct(estimate, truth), 2.5, 1e-9);
  EXPECT_NEAR(centre_error_pct(truth, truth), 0.0, 1e-12);
}

TEST(Camera, IntrinsicsFromFieldOfView) {
  Intrinsics k = Intrinsics::from_fov_x(0.6911112070083618, 800, 800);
  EXPECT_NEAR(k.fx, 1111.111, 0.01);
  EXPECT_DOUBLE_EQ(k.cx, 400.0);
  Intrinsics s = k.scaled_to(400, 400);
  EXPECT_NEAR(s.fx, 555.5555, 0.01);
  EXPECT_DOUBLE_EQ(s.cy, 200.0);
}

TEST(Dataset, LoadsMadSimLayout) {
  fs::path root = write_object(testkit::temp_dir("obj"));
  MadSimObject obj = open_madsim(root);
  ASSERT_EQ(obj.references.size(), 3u);
  EXPECT_EQ(obj.references[1].name, "train/good/1.png");
  ASSERT_EQ(obj.queries.size(), 2u);
  EXPECT_EQ(obj.queries[0].name, "test/Burrs/0.png");
  EXPECT_EQ(obj.queries[0].type, "Burrs");
  EXPECT_TRUE(obj.queries[0].mask_path.has_value());
  EXPECT_FALSE(obj.queries[1].mask_path.has_value());
  EXPECT_EQ(obj.intrinsics.width, 32);
  Image mask = load_mask(obj, obj.queries[0]);
  EXPECT_EQ(mask.at(3, 4, 0), 1.0f);
  EXPECT_EQ(mask.at(4, 4, 0), 0.0f);
  EXPECT_EQ(load_mask(obj, obj.queries[1]).pixels, std::vector<float>(32 * 32, 0.0f));

  MadSimObject half = open_madsim(root, {16});
  EXPECT_EQ(half.intrinsics.width, 16);
  EXPECT_NEAR(half.intrinsics.fx, obj.intrinsics.fx / 2, 1e-9);
  Image img = load_rgb(half, half.references[0].image_path);
  EXPECT_EQ(img.width, 16);
  EXPECT_NEAR(img.at(5, 5, 1), 128.0f / 255.0f, 1e-3);
}

TEST(Dataset, RgbaIsCompositedOntoWhite) {
  fs::path dir = testkit::temp_dir("rgba");
  Image rgba(4, 4, 4, 0.0f);  // fully transparent black
  rgba.at(1, 1, 0) = 1.0f;    // one opaque red pixel
  rgba.at(1, 1, 3) = 1.0f;
  write_png(dir / "a.png", rgba);
  Image rgb = to_rgb_over(read_image(dir / "a.png"));
  ASSERT_EQ(rgb.channels, 3);
  EXPECT_EQ(rgb.at(0, 0, 0), 1.0f);
  EXPECT_EQ(rgb.at(0, 0, 2), 1.0f);
  EXPECT_EQ(rgb.at(1, 1, 0), 1.0f);
  EXPECT_EQ(rgb.at(1, 1, 1), 0.0f);
}

TEST(Dataset, TransformsRoundTrip) {
  fs::path dir = testkit::temp_dir("tf");
  Transforms t;
  t.camera_angle_x = 0.5;
  t.width = 64;
  t.frames.push_back({"a/b", look_at_origin_c2w({1, 2, 3})});
  write_transforms(dir / "t.json", t);
  Transforms r = read_transforms(dir / "t.json");
  EXPECT_DOUBLE_EQ(r.camera_angle_x, 0.5);
  EXPECT_EQ(r.width, 64);
  EXPECT_FALSE(r.height.has_value());
  ASSERT_EQ(r.frames.size(), 1u);
  EXPECT_EQ(r.frames[0].file_path, "a/b");
  EXPECT_NEAR((r.frames[0].c2w_blender - t.frames[0].c2w_blender).norm(), 0, 1e-12);
}

TEST(DatasetBadInput, MissingDirectoryAndTransforms) {
  fs::path root = testkit::temp_dir("missing");
  expect_error_naming([&] { open_madsim(root / "nope"); }, "nope", "not found");
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "not found");
}

TEST(DatasetBadInput, TruncatedAndIllFormedJson) {
  fs::path root = write_object(testkit::temp_dir("obj"));
  std::string text = read_text_file(root / "transforms.json");
  std::ofstream(root / "transforms.json") << text.substr(0, text.size() / 2);
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "invalid JSON");
  std::ofstream(root / "transforms.json") << R"({"camera_angle_x": 0.7})";
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "frames");
  std::ofstream(root / "transforms.json") << R"({"camera_angle_x": 0.7, "frames": [{"file_path": "x", "transform_matrix": [[1,0,0]]}]})";
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "4x4");
  std::ofstream(root / "transforms.json") << R"({"frames": []})";
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "camera_angle_x");
  // A number past double (found by fuzz_transforms): the parser's out_of_range, not a raw one.
  std::ofstream(root / "transforms.json") << R"({"camera_angle_x": 8e88888888888, "frames": []})";
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "invalid JSON");
  // An image side no int holds (the cast was undefined and read as -2147483648), and NaN-like.
  std::ofstream(root / "transforms.json") << R"({"camera_angle_x": 0.7, "w": 1e12, "frames": []})";
  expect_error_naming([&] { read_transforms(root / "transforms.json"); }, "transforms.json",
                      "'w' is 1000000000000.0, above the largest image side");
  std::ofstream(root / "transforms.json") << R"({"camera_angle_x": 0.7, "h": -3, "frames": []})";
  expect_error_naming([&] { read_transforms(root / "transforms.json"); }, "transforms.json", "'h' must be a positive");
}

TEST(DatasetBadInput, CorruptPng) {
  fs::path root = write_object(testkit::temp_dir("obj"));
  std::string png = read_text_file(root / "train/good/1.png");
  std::ofstream(root / "train/good/1.png", std::ios::binary) << png.substr(0, 40);  // truncated
  MadSimObject obj;
  try {
    obj = open_madsim(root);  // header may still parse; decoding must fail
    load_rgb(obj, obj.references[1].image_path);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("train/good/1.png: truncated PNG"), std::string::npos) << e.what();
  }
  // One flipped byte inside the image data: caught by the chunk checksum.
  png[png.size() / 2] ^= 0x40;
  std::ofstream(root / "train/good/1.png", std::ios::binary) << png;
  expect_error_naming([&] { open_madsim(root); }, "train/good/1.png", "checksum mismatch");
  std::ofstream(root / "train/good/1.png", std::ios::binary) << "this is not a png at all";
  expect_error_naming([&] { open_madsim(root); }, "train/good/1.png", "not a PNG");
}

TEST(DatasetBadInput, SizeDiffersFromSiblings) {
  fs::path root = write_object(testkit::temp_dir("obj"));
  write_png(root / "train/good/2.png", Image(31, 32, 3, 0.5f));
  expect_error_naming([&] { open_madsim(root); }, "train/good/2.png", "siblings are 32x32");
}

TEST(DatasetBadInput, MissingImageAndMask) {
  fs::path root = write_object(testkit::temp_dir("obj"));
  fs::remove(root / "train/good/0.png");
  expect_error_naming([&] { open_madsim(root); }, "train/good/0.png", "not found");
  root = write_object(testkit::temp_dir("obj2"));
  fs::remove(root / "ground_truth/Burrs/0_mask.png");
  expect_error_naming([&] { open_madsim(root); }, "0_mask.png", "mask not found");
}

TEST(DatasetBadInput, MirroredCameraAndSizeMismatchNameTheFrame) {
  fs::path root = write_object(testkit::temp_dir("obj"));
  Transforms t = read_transforms(root / "transforms.json");
  Transforms mirrored = t;
  mirrored.frames[1].c2w_blender.col(0) *= -1;  // orthonormal, determinant -1
  write_transforms(root / "transforms.json", mirrored);
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "frames[1]: 'transform_matrix' is a reflection");
  Transforms projective = t;
  projective.frames[2].c2w_blender(3, 0) = 0.5;
  write_transforms(root / "transforms.json", projective);
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "frames[2]: 'transform_matrix' last row");
  Transforms tall = t;
  tall.width = 32;
  tall.height = 31;
  write_transforms(root / "transforms.json", tall);
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "'h' is 31 but the images are 32 px high");
  tall.height = 32;
  write_transforms(root / "transforms.json", tall);
  EXPECT_EQ(open_madsim(root).references.size(), 3u);
}

// NeRF-synthetic's layout: transforms_train.json naming ./train/r_<n> without extension,
// RGBA images, and a test/ folder of its own (r_<n>.png beside depth and normal maps).
TEST(Dataset, LoadsNerfSyntheticReferences) {
  const fs::path root = testkit::temp_dir("lego");
  Transforms t;
  t.camera_angle_x = 0.6911;
  for (int i = 0; i < 3; ++i) {
    t.frames.push_back({"./train/r_" + std::to_string(i), look_at_origin_c2w({4 * std::cos(2.0 * i), 4 * std::sin(2.0 * i), 1})});
    write_png(root / "train" / ("r_" + std::to_string(i) + ".png"), Image(24, 24, 4, 0.25f));
  }
  write_transforms(root / "transforms_train.json", t);
  write_transforms(root / "transforms_test.json", t);
  write_png(root / "test" / "r_0.png", Image(24, 24, 4, 0.5f));
  write_png(root / "test" / "r_0_depth_0000.png", Image(24, 24, 1, 0.5f));
  const MadSimObject obj = open_madsim(root);
  ASSERT_EQ(obj.references.size(), 3u);
  EXPECT_EQ(obj.references[2].name, "train/r_2.png");
  EXPECT_TRUE(obj.queries.empty()) << "NeRF-synthetic's test/ holds no MAD-Sim queries";
  EXPECT_EQ(obj.file_width, 24);
  const Image rgb = load_rgb(obj, obj.references[0].image_path);
  EXPECT_EQ(rgb.channels, 3);
  EXPECT_NEAR(rgb.at(0, 0, 0), 0.25f * 0.25f + 0.75f, 1e-2) << "RGBA composited onto white";
}

// A photo as other tools write it: `type` samples of `value` (OpenImageIO picks the format
// from the extension).
void write_photo(const fs::path& path, int size, float value, OIIO::TypeDesc type) {
  fs::create_directories(path.parent_path());
  auto out = OIIO::ImageOutput::create(path.string());
  ASSERT_TRUE(out) << path;
  OIIO::ImageSpec spec(size, size, 3, type);
  ASSERT_TRUE(out->open(path.string(), spec)) << out->geterror();
  const std::vector<float> pixels(std::size_t(size) * size * 3, value);
  ASSERT_TRUE(out->write_image(OIIO::TypeDesc::FLOAT, pixels.data())) << out->geterror();
  ASSERT_TRUE(out->close());
}

// JPEG, TIFF and 16-bit PNG work wherever 8-bit PNG does: references (also named without
// an extension), queries, and the images detect is given; their outputs never collide.
TEST(Dataset, JpegTiffAnd16BitPngLoadLikePng) {
  const fs::path root = write_object(testkit::temp_dir("formats"));
  fs::remove(root / "train/good/0.png");
  fs::remove(root / "train/good/1.png");
  fs::remove(root / "train/good/2.png");
  write_photo(root / "train/good/0.jpg", 32, 0.5f, OIIO::TypeDesc::UINT8);
  write_photo(root / "train/good/1.tif", 32, 0.5f, OIIO::TypeDesc::UINT16);
  write_photo(root / "train/good/2.png", 32, 0.5f, OIIO::TypeDesc::UINT16);
  write_photo(root / "test/good/1.jpeg", 32, 0.9f, OIIO::TypeDesc::UINT8);
  const MadSimObject obj = open_madsim(root);
  ASSERT_EQ(obj.references.size(), 3u);
  EXPECT_EQ(obj.references[0].name, "train/good/0.jpg");
  EXPECT_EQ(obj.references[1].name, "train/good/1.tif");
  for (const ReferenceView& v : obj.references) {
    const Image rgb = load_rgb(obj, v.image_path);
    EXPECT_NEAR(rgb.at(5, 5, 1), 0.5f, 0.01f) << v.name;
  }
  ASSERT_EQ(obj.queries.size(), 3u);

  std::vector<fs::path> files;
  std::vector<std::string> names;
  write_photo(root / "test/good/0.jpg", 32, 0.9f, OIIO::TypeDesc::UINT8);
  collect_images({(root / "test" / "good").string()}, files, names);
  EXPECT_EQ(names, (std::vector<std::string>{"0.jpg", "0.png", "1.jpeg"}));
  std::set<fs::path> outputs;
  for (const std::string& n : names) outputs.insert(output_name(n, ".png"));
  EXPECT_EQ(outputs.size(), names.size()) << "0.jpg and 0.png keep apart";
  EXPECT_EQ(output_name("Burrs/0.png", ".exr"), fs::path("Burrs/0.exr"));
  EXPECT_EQ(output_name("0.JPG", ".png"), fs::path("0.JPG.png"));
  EXPECT_TRUE(is_image_file("a/B.TIFF"));
  EXPECT_FALSE(is_image_file("a/b.txt"));
}

// The camera in pixels, as nerfstudio and instant-ngp write it: at the top level or in
// every frame; the same camera as camera_angle_x gives when it says the same.
TEST(Dataset, CameraInPixelsAsNerfstudioWritesIt) {
  fs::path root = write_object(testkit::temp_dir("pixels"));
  const MadSimObject by_angle = open_madsim(root);
  nlohmann::json doc = nlohmann::json::parse(read_text_file(root / "transforms.json"));
  doc.erase("camera_angle_x");
  doc["fl_x"] = by_angle.intrinsics.fx;
  doc["fl_y"] = by_angle.intrinsics.fy;
  doc["cx"] = 16.0;
  doc["cy"] = 16.0;
  write_text_atomically(root / "transforms.json", doc.dump());
  const MadSimObject same = open_madsim(root);
  EXPECT_NEAR(same.intrinsics.fx, by_angle.intrinsics.fx, 1e-12);
  EXPECT_NEAR(same.intrinsics.fy, by_angle.intrinsics.fy, 1e-12);
  EXPECT_EQ(same.intrinsics.cx, by_angle.intrinsics.cx);
  EXPECT_EQ(same.intrinsics.cy, by_angle.intrinsics.cy);

  // Per frame (nerfstudio's multi-camera form with one camera), off-centre, fx != fy; at a
  // load size the camera scales with the images.
  doc = nlohmann::json::parse(read_text_file(root / "transforms.json"));
  for (const char* key : {"fl_x", "fl_y", "cx", "cy"}) doc.erase(key);
  for (auto& f : doc["frames"]) f.update({{"fl_x", 40.0}, {"fl_y", 42.0}, {"cx", 15.0}, {"cy", 17.5}});
  write_text_atomically(root / "transforms.json", doc.dump());
  const MadSimObject framed = open_madsim(root, LoadOptions{.size = 16});
  EXPECT_EQ(framed.intrinsics.width, 16);
  EXPECT_NEAR(framed.intrinsics.fx, 20.0, 1e-12);
  EXPECT_NEAR(framed.intrinsics.fy, 21.0, 1e-12);
  EXPECT_NEAR(framed.intrinsics.cx, 7.5, 1e-12);
  EXPECT_NEAR(framed.intrinsics.cy, 8.75, 1e-12);
  const Transforms back = read_transforms(root / "transforms.json");
  // A frame's keys override the file's: the principal point at the top, the focal
  // lengths per frame, is the same camera.
  nlohmann::json split = doc;
  split["cx"] = 15.0;
  split["cy"] = 17.5;
  for (auto& f : split["frames"]) f.erase("cx"), f.erase("cy");
  write_text_atomically(root / "split.json", split.dump());
  const Transforms merged = read_transforms(root / "split.json");
  EXPECT_EQ(merged.pixels->cx, 15.0);
  EXPECT_EQ(merged.pixels->fy, 42.0);
  split["camera_model"] = "OPENCV_FISHEYE";
  write_text_atomically(root / "split.json", split.dump());
  expect_error_naming([&] { read_transforms(root / "split.json"); }, "split.json", "OPENCV_FISHEYE is not supported");
  write_transforms(root / "round.json", back);
  EXPECT_EQ(read_transforms(root / "round.json").pixels->fy, 42.0);

  // One camera only, no lens distortion, a principal point on the image.
  doc["frames"][2]["fl_x"] = 41.0;
  write_text_atomically(root / "transforms.json", doc.dump());
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "frames[2]: its camera (fl_x, fl_y, cx, cy) differs");
  doc["frames"][2]["fl_x"] = 40.0;
  doc["frames"][1]["k1"] = -0.05;
  write_text_atomically(root / "transforms.json", doc.dump());
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "frames[1]: its lens distortion (k1, k2, k3, p1, p2) differs");
  doc["frames"][1]["k1"] = 0.0;  // explicit zeros are an undistorted camera
  for (auto& f : doc["frames"]) f["cx"] = 40.0;
  write_text_atomically(root / "transforms.json", doc.dump());
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "principal point (cx, cy) lies outside");
  for (auto& f : doc["frames"]) f["fl_x"] = -3.0;
  write_text_atomically(root / "transforms.json", doc.dump());
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "'fl_x' must be a positive number");
}

// A COLMAP sparse model (sparse/0, text or binary, as `colmap mapper` writes it) poses the
// references in images/ as transforms.json does: the same poses and camera.
TEST(Dataset, LoadsReferencesPosedByAColmapSparseModel) {
  const fs::path root = write_object(testkit::temp_dir("colmap"));
  const MadSimObject truth = open_madsim(root);
  fs::remove(root / "transforms.json");
  const Intrinsics& k = truth.intrinsics;
  for (bool binary : {false, true})
    for (const auto& [model, id, params] :
         {std::tuple<std::string, int, std::vector<double>>{"PINHOLE", 1, {k.fx, k.fy, k.cx, k.cy}},
          {"SIMPLE_RADIAL", 2, {k.fx, k.cx, k.cy, 0.0}},
          {"OPENCV", 4, {k.fx, k.fy, k.cx, k.cy, 0, 0, 0, 0}}}) {
      const std::string what = model + (binary ? " binary" : " text");
      testkit::write_colmap_model(truth, root / "sparse" / "0", model, id, params, binary);
      const MadSimObject obj = open_madsim(root);
      EXPECT_EQ(obj.poses_file.filename(), binary ? "images.bin" : "images.txt") << what;
      ASSERT_EQ(obj.references.size(), truth.references.size()) << what;
      for (std::size_t i = 0; i < obj.references.size(); ++i) {
        EXPECT_EQ(obj.references[i].name, "images/" + truth.references[i].image_path.filename().string()) << what;
        EXPECT_LT((obj.references[i].cam_from_world.R - truth.references[i].cam_from_world.R).norm(), 1e-12) << what;
        EXPECT_LT((obj.references[i].cam_from_world.t - truth.references[i].cam_from_world.t).norm(), 1e-12) << what;
      }
      EXPECT_NEAR(obj.intrinsics.fx, k.fx, 1e-12) << what;
      EXPECT_NEAR(obj.intrinsics.fy, k.fy, 1e-12) << what;
      EXPECT_EQ(obj.intrinsics.cx, k.cx) << what;
      EXPECT_EQ(obj.intrinsics.cy, k.cy) << what;
      EXPECT_EQ(obj.queries.size(), truth.queries.size()) << what;
    }
}

// What a COLMAP model cannot give splatpose is one line naming the file: lens distortion,
// a fisheye model, a size other than the images', truncation, an unknown camera.
TEST(DatasetBadInput, ColmapModelProblemsNameTheFile) {
  const fs::path root = write_object(testkit::temp_dir("colmap_bad"));
  const MadSimObject truth = open_madsim(root);
  fs::remove(root / "transforms.json");
  const Intrinsics& k = truth.intrinsics;
  const fs::path dir = root / "sparse" / "0";
  testkit::write_colmap_model(truth, dir, "OPENCV", 4, {k.fx, k.fy, k.cx, k.cy, -0.05, 0, 0, 0}, false);
  expect_error_naming([&] { open_madsim(root); }, "images.txt", "has lens distortion; undistort the images first");
  testkit::write_colmap_model(truth, dir, "OPENCV_FISHEYE", 5, {k.fx, k.fy, k.cx, k.cy, 0, 0, 0, 0}, true);
  expect_error_naming([&] { open_madsim(root); }, "images.bin", "OPENCV_FISHEYE, a fisheye or FOV model");
  testkit::write_colmap_model(truth, dir, "PINHOLE", 1, {k.fx, k.fy, k.cx}, false);
  expect_error_naming([&] { open_madsim(root); }, "cameras.txt", "PINHOLE takes 4 parameters, not 3");
  testkit::write_colmap_model(truth, dir, "PINHOLE", 1, {k.fx, k.fy, k.cx, k.cy}, true);
  const std::string whole = read_text_file(dir / "images.bin");
  write_text_atomically(dir / "images.bin", whole.substr(0, whole.size() - 5));
  expect_error_naming([&] { open_madsim(root); }, "images.bin", "truncated");
  testkit::write_colmap_model(truth, dir, "PINHOLE", 1, {k.fx, k.fy, k.cx, k.cy}, false);
  std::string text = read_text_file(dir / "images.txt");
  text.replace(text.find(" 1 0.png"), 8, " 7 0.png");
  write_text_atomically(dir / "images.txt", text);
  expect_error_naming([&] { open_madsim(root); }, "images.txt", "names camera 7, which cameras does not list");
  testkit::write_colmap_model(truth, dir, "PINHOLE", 1, {k.fx * 2, k.fy, k.cx, k.cy}, false);
  std::string cams = read_text_file(dir / "cameras.txt");
  cams.replace(cams.find(" " + std::to_string(truth.file_width) + " "), 4, " 64 ");
  write_text_atomically(dir / "cameras.txt", cams);
  expect_error_naming([&] { open_madsim(root); }, "cameras.txt", "the camera is 64x32, the images are 32x32");
}

// A smooth test pattern, so bilinear sampling is near exact.
Image pattern(int w, int h) {
  Image img(w, h, 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c)
        img.at(x, y, c) = float(0.5 + 0.4 * std::sin(0.11 * x + 0.7 * c) * std::cos(0.07 * y - 0.3 * c));
  return img;
}

// undistort() is OpenCV's initUndistortRectifyMap + remap onto the same camera (the
// independent reference), and undoes what OpenCV's inverse of the model did.
TEST(Distortion, UndistortMatchesOpenCvAndUndoesTheLens) {
  const Intrinsics k{120, 90, 100, 104, 61, 44};
  for (const Distortion& d : {Distortion{-0.12, 0.03, 0.0, 0.001, -0.002}, Distortion{0.08, -0.01, 0.002, 0, 0}}) {
    EXPECT_EQ(distortion_problem(d, k), "");
    const Image in = pattern(k.width, k.height);
    const Image ours = undistort(in, k, d);
    cv::Mat map_x, map_y;
    cv::initUndistortRectifyMap(testkit::opencv_camera(k), testkit::opencv_coefficients(d), cv::noArray(), testkit::opencv_camera(k),
                                cv::Size(k.width, k.height), CV_32FC1, map_x, map_y);
    cv::Mat src(in.height, in.width, CV_32FC3, const_cast<float*>(in.pixels.data())), theirs;
    cv::remap(src, theirs, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    double worst = 0;
    for (int y = 0; y < k.height; ++y)
      for (int x = 0; x < k.width; ++x)
        for (int c = 0; c < 3; ++c)
          worst = std::max(worst, double(std::abs(ours.at(x, y, c) - theirs.at<cv::Vec3f>(y, x)[c])));
    EXPECT_LT(worst, 2e-3) << "k1 " << d.k1;  // remap's fixed-point weights (1/32 px)
    // Lens applied by OpenCV's inverse, then undone: the pinhole image again, away from
    // the border (what the lens pushed out of the frame cannot come back).
    const Image back = undistort(testkit::distort_with_opencv(in, k, d), k, d);
    double inner = 0;
    for (int y = 15; y < k.height - 15; ++y)
      for (int x = 15; x < k.width - 15; ++x)
        for (int c = 0; c < 3; ++c) inner = std::max(inner, double(std::abs(back.at(x, y, c) - in.at(x, y, c))));
    EXPECT_LT(inner, 5e-3) << "k1 " << d.k1;
  }
  // A lens whose radial map folds back inside the image cannot be undone.
  EXPECT_NE(distortion_problem(Distortion{-0.9, 0, 0, 0, 0}, k).find("folds back"), std::string::npos);
  EXPECT_NE(distortion_problem(Distortion{0, 0, 0, 0.3, 0}, k).find("tangential"), std::string::npos);
}

// transforms.json's k1 k2 k3 p1 p2 (nerfstudio's OPENCV camera): the references load
// undistorted onto the same pinhole camera, masks too; a lens that cannot be undone, a
// fisheye coefficient and frames that disagree are one line naming the file and frame.
TEST(Dataset, LensDistortionIsUndoneWhereImagesAreRead) {
  const fs::path root = write_object(testkit::temp_dir("lens"), 96);
  nlohmann::json doc = nlohmann::json::parse(read_text_file(root / "transforms.json"));
  const MadSimObject pinhole = open_madsim(root);
  const Distortion d{-0.1, 0.02, 0, 0.001, 0};
  const Image truth = pattern(96, 96);
  write_png(root / "train/good/0.png", testkit::distort_with_opencv(truth, pinhole.intrinsics, d));
  Image mask(96, 96, 1, 0.0f);
  for (int y = 60; y < 80; ++y)
    for (int x = 60; x < 80; ++x) mask.at(x, y, 0) = 1.0f;
  write_png(root / "ground_truth/Burrs/0_mask.png", testkit::distort_with_opencv(mask, pinhole.intrinsics, d));
  doc.update({{"k1", d.k1}, {"k2", d.k2}, {"p1", d.p1}});
  write_text_atomically(root / "transforms.json", doc.dump());
  const MadSimObject lens = open_madsim(root);
  EXPECT_EQ(lens.distortion, d);
  const Image rgb = load_rgb(lens, lens.references[0].image_path);
  double inner = 0;
  for (int y = 12; y < 84; ++y)
    for (int x = 12; x < 84; ++x)
      for (int c = 0; c < 3; ++c) inner = std::max(inner, double(std::abs(rgb.at(x, y, c) - truth.at(x, y, c))));
  EXPECT_LT(inner, 0.01);  // 8-bit PNG between
  const auto burrs = std::find_if(lens.queries.begin(), lens.queries.end(), [](const QueryImage& q) { return q.mask_path; });
  ASSERT_NE(burrs, lens.queries.end());
  const Image m = load_mask(lens, *burrs);
  int wrong = 0;
  for (int y = 0; y < 96; ++y)
    for (int x = 0; x < 96; ++x) wrong += (m.at(x, y, 0) > 0.5f) != (mask.at(x, y, 0) > 0.5f);
  EXPECT_LE(wrong, 80) << "the square's edge may move by a pixel";  // its perimeter
  const Transforms round = read_transforms(root / "transforms.json");
  write_transforms(root / "round.json", round);
  EXPECT_EQ(read_transforms(root / "round.json").distortion, d);

  doc["k1"] = -2.0;  // the slope of the radial map turns negative 0.41 focal lengths out
  write_text_atomically(root / "transforms.json", doc.dump());
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "folds back");
  doc["k1"] = d.k1;
  doc["frames"][2]["k2"] = 0.05;
  write_text_atomically(root / "transforms.json", doc.dump());
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "frames[2]: its lens distortion (k1, k2, k3, p1, p2) differs");
  doc["frames"][2].erase("k2");
  doc["k4"] = 0.01;
  write_text_atomically(root / "transforms.json", doc.dump());
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "'k4' is a fisheye coefficient");
  doc.erase("k4");
  doc["p2"] = "x";
  write_text_atomically(root / "transforms.json", doc.dump());
  expect_error_naming([&] { open_madsim(root); }, "transforms.json", "'p2' must be a finite number");
}

TEST(AtomicWrite, FailureLeavesNothingBehind) {
  fs::path dir = testkit::temp_dir("atomic");
  EXPECT_THROW(write_atomically(dir / "out.txt", [](const fs::path& tmp) {
                 std::ofstream(tmp) << "partial";
                 throw Error("interrupted");
               }),
               Error);
  EXPECT_TRUE(testkit::list_files(dir).empty());
  write_text_atomically(dir / "out.txt", "done");
  EXPECT_EQ(testkit::list_files(dir), std::vector<std::string>{"out.txt"});
  // A rename that fails (the target is a folder with files in it) says why, not "Success".
  fs::create_directories(dir / "taken" / "inside");
  try {
    write_text_atomically(dir / "taken", "x");
    ADD_FAILURE() << "rename over a non-empty folder succeeded";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("cannot rename temporary file into place"), std::string::npos) << what;
    EXPECT_EQ(what.find("Success"), std::string::npos) << what;
  }
  EXPECT_EQ(testkit::list_files(dir), (std::vector<std::string>{"out.txt"})) << "no temporary file left";
}

// A write that fails part way (a full disk; here a file-size limit, which fails the same
// way with EFBIG) is an error naming the file, and leaves nothing under its name: no
// empty or truncated image, no temporary file.
TEST(AtomicWrite, AFailedImageWriteLeavesNoFile) {
  fs::path dir = testkit::temp_dir("atomic-full");
  Image noise(96, 96, 3);
  std::mt19937 rng(4);
  std::uniform_real_distribution<float> u(0, 1);
  for (float& v : noise.pixels) v = u(rng);
  for (const char* name : {"frame.png", "map.exr"}) {
    const fs::path target = dir / name;
    try {
      testkit::FileSizeLimit limit(4096);  // a 96x96 noise image takes ~27 kB
      if (target.extension() == ".png") write_png(target, noise);
      else write_float_image(target, noise);
      ADD_FAILURE() << name << ": a write past the limit succeeded";
    } catch (const Error& e) {
      const std::string what = e.what();
      EXPECT_NE(what.find(name), std::string::npos) << what;
      EXPECT_NE(what.find("write failed"), std::string::npos) << what;
    }
    EXPECT_TRUE(testkit::list_files(dir).empty()) << name;
  }
  write_png(dir / "frame.png", noise);  // the limit is gone: the same write succeeds
  EXPECT_EQ(read_image(dir / "frame.png").pixels.size(), noise.pixels.size());
}

// What kill -9 leaves behind (temporaries named after a process that is gone) is swept;
// a live process's temporaries (another run's) and everything else stay.
TEST(AtomicWrite, StaleTemporariesOfDeadRunsAreSwept) {
  const fs::path dir = testkit::temp_dir("stale");
  const std::string dead = std::to_string(testkit::dead_pid()), alive = std::to_string(::getpid());
  auto touch = [&](const fs::path& rel) {
    fs::create_directories((dir / rel).parent_path());
    std::ofstream(dir / rel) << "x";
  };
  touch("heatmaps/test/Burrs/0.tmp-" + dead + ".png");
  touch("sparse.tmp-" + dead + "/0/cameras.bin");
  touch("model.tmp-" + dead + ".json");
  touch("object.synth-tmp-" + dead + "/transforms.json");
  touch("checkpoint.tmp-" + alive + ".json");
  touch("notes.tmp-12ab.txt");
  touch("heatmaps/test/Burrs/1.png");
  EXPECT_EQ(remove_stale_temporaries(dir, false, "object."), 1u);
  EXPECT_EQ(remove_stale_temporaries(dir, true), 3u);
  EXPECT_EQ(testkit::list_files(dir), (std::vector<std::string>{"checkpoint.tmp-" + alive + ".json",
                                                                "heatmaps/test/Burrs/1.png", "notes.tmp-12ab.txt"}));
}

}  // namespace

// Shrinking scales the whole image (a stale display window once made it crop the top-left).
TEST(ResizeImage, ShrinksTheWholeImageAndKeepsTheMean) {
  splatpose::Image img(40, 20, 3);
  for (int y = 0; y < 20; ++y)
    for (int x = 0; x < 40; ++x) {
      img.at(x, y, 0) = x < 20 ? 1.0f : 0.0f;  // left half red
      img.at(x, y, 1) = y < 10 ? 1.0f : 0.0f;  // top half green
      img.at(x, y, 2) = float(x) / 39.0f;      // ramp
    }
  const splatpose::Image small = splatpose::resize_image(img, 10, 5);
  ASSERT_EQ(small.width, 10);
  ASSERT_EQ(small.height, 5);
  EXPECT_GT(small.at(0, 0, 0), 0.9f);
  EXPECT_LT(small.at(9, 4, 0), 0.1f);
  EXPECT_GT(small.at(9, 0, 1), 0.9f);
  EXPECT_LT(small.at(0, 4, 1), 0.1f);
  double mean_in = 0, mean_out = 0;
  for (int x = 0; x < 40; ++x) mean_in += img.at(x, 0, 2) / 40.0;
  for (int x = 0; x < 10; ++x) mean_out += small.at(x, 2, 2) / 10.0;
  EXPECT_NEAR(mean_out, mean_in, 0.02);
  EXPECT_GT(small.at(9, 2, 2), 0.85f);
}

TEST(Dataset, CollectedImageNamesAreUniqueOutputPaths) {
  const std::filesystem::path root = testkit::temp_dir("collect_names");
  for (const char* d : {"a/x", "b/x", "c"}) std::filesystem::create_directories(root / d);
  for (const char* f : {"a/x/0.png", "b/x/0.png", "c/0.png", "c/1.png"}) write_png(root / f, Image(4, 4, 3, 0.5f));
  std::vector<std::filesystem::path> files;
  std::vector<std::string> names;
  // Same file name in three folders, one of them also inside a folder given whole, and one
  // file given twice (once through a "./" path).
  collect_images({(root / "a/x/0.png").string(), (root / "b/x/0.png").string(), (root / "c").string(),
                  (root / "c/./1.png").string()},
                 files, names);
  ASSERT_EQ(files.size(), 4u);
  EXPECT_EQ(names, (std::vector<std::string>{"a/x/0.png", "b/x/0.png", "c/0.png", "1.png"}));
  // Unique names stay as they were.
  files.clear();
  names.clear();
  collect_images({(root / "c").string()}, files, names);
  EXPECT_EQ(names, (std::vector<std::string>{"0.png", "1.png"}));
}

namespace {

std::uint32_t crc32(const std::string& bytes) {
  std::uint32_t c = 0xFFFFFFFFu;
  for (unsigned char b : bytes) {
    c ^= b;
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
  }
  return ~c;
}

std::string be32(std::uint32_t v) {
  return {char(v >> 24), char(v >> 16), char(v >> 8), char(v)};
}

std::string png_chunk(const std::string& type, const std::string& data) {
  return be32(std::uint32_t(data.size())) + type + data + be32(crc32(type + data));
}

}  // namespace

TEST(DatasetBadInput, HugeImageHeaderIsRefusedBeforeAllocating) {
  const fs::path dir = testkit::temp_dir("huge_png");
  // A 60-byte file whose well-formed header claims 100000 x 100000 RGB pixels.
  const std::string ihdr = be32(100000) + be32(100000) + std::string{8, 2, 0, 0, 0};
  std::ofstream(dir / "huge.png", std::ios::binary)
      << std::string("\x89PNG\r\n\x1a\n", 8) + png_chunk("IHDR", ihdr) + png_chunk("IDAT", std::string(4, '\0')) +
             png_chunk("IEND", "");
  expect_error_naming([&] { read_image(dir / "huge.png"); }, "huge.png", "above the limit of 100000000");
  // The limit is the user's to raise or lower.
  write_png(dir / "small.png", Image(200, 100, 3, 0.5f));
  EXPECT_EQ(read_image(dir / "small.png").width, 200);
  ::setenv("SPLATPOSE_MAX_IMAGE_PIXELS", "10000", 1);
  expect_error_naming([&] { read_image(dir / "small.png"); }, "small.png", "20000 pixels), above the limit of 10000");
  ::setenv("SPLATPOSE_MAX_IMAGE_PIXELS", "lots", 1);
  EXPECT_THROW(read_image(dir / "small.png"), Error);
  ::unsetenv("SPLATPOSE_MAX_IMAGE_PIXELS");
  EXPECT_EQ(read_image(dir / "small.png").height, 100);
}
