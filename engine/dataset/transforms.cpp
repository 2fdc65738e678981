#include "engine/dataset/transforms.hpp"

#include <cmath>
#include <nlohmann/json.hpp>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"

namespace splatpose {

namespace fs = std::filesystem;
using nlohmann::json;

namespace {
constexpr int kMaxTransformsImageSide = 1 << 20;

double positive_number(const fs::path& path, const json& j, const char* key, const std::string& where) {
  if (!j[key].is_number() || !std::isfinite(j[key].get<double>()) || !(j[key].get<double>() > 0))
    fail_file(path, where + "'" + key + "' must be a positive number");
  return j[key].get<double>();
}

PixelCamera pixel_camera(const fs::path& path, const json& j, const std::string& where) {
  PixelCamera c;
  if (!j.contains("fl_x")) fail_file(path, where + "'fl_y', 'cx' or 'cy' without 'fl_x'");
  c.fx = positive_number(path, j, "fl_x", where);
  c.fy = j.contains("fl_y") ? positive_number(path, j, "fl_y", where) : c.fx;
  if (j.contains("cx")) c.cx = positive_number(path, j, "cx", where);
  if (j.contains("cy")) c.cy = positive_number(path, j, "cy", where);
  return c;
}

// A frame's camera: its own fl_x, fl_y, cx, cy over the file's (nerfstudio's rule).
json camera_keys(const json& file, const json& frame) {
  json c = json::object();
  for (const char* key : {"fl_x", "fl_y", "cx", "cy"})
    if (frame.is_object() && frame.contains(key)) c[key] = frame[key];
    else if (file.contains(key)) c[key] = file[key];
  return c;
}

// A frame's lens distortion (OpenCV's k1 k2 k3 p1 p2), its own keys over the file's. A
// fisheye projection is not a pinhole even with zero coefficients, and k4 belongs to one.
Distortion read_distortion(const fs::path& path, const json& file, const json& frame, const std::string& where) {
  for (const json* j : {&file, &frame})
    if (j->contains("camera_model") && (*j)["camera_model"].is_string() &&
        (*j)["camera_model"].get<std::string>().find("FISHEYE") != std::string::npos)
      fail_file(path, where + "camera_model " + (*j)["camera_model"].get<std::string>() +
                          " is not supported: splatpose takes pinhole cameras with OpenCV's distortion (k1, k2, k3, "
                          "p1, p2)");
  Distortion d;
  for (const auto& [key, value] : {std::pair<const char*, double*>{"k1", &d.k1}, {"k2", &d.k2}, {"k3", &d.k3},
                                   {"p1", &d.p1}, {"p2", &d.p2}, {"k4", nullptr}}) {
    const json* j = frame.is_object() && frame.contains(key) ? &frame : file.contains(key) ? &file : nullptr;
    if (!j) continue;
    const json& v = (*j)[key];
    if (!v.is_number() || !std::isfinite(v.get<double>())) fail_file(path, where + "'" + key + "' must be a finite number");
    if (!value) {
      if (v.get<double>() != 0) fail_file(path, where + "'k4' is a fisheye coefficient: splatpose takes OpenCV's pinhole "
                                                        "distortion (k1, k2, k3, p1, p2)");
      continue;
    }
    *value = v.get<double>();
  }
  return d;
}
}  // namespace

Intrinsics camera_of(const Transforms& t, int width, int height) {
  if (!t.pixels) return Intrinsics::from_fov_x(t.camera_angle_x, width, height);
  return Intrinsics{width, height, t.pixels->fx, t.pixels->fy, t.pixels->cx.value_or(width / 2.0),
                    t.pixels->cy.value_or(height / 2.0)};
}

Transforms read_transforms(const fs::path& path) {
  std::string text = read_text_file(path);
  json doc;
  try {
    doc = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for a number past double
    fail_file(path, std::string("invalid JSON (") + e.what() + ")");
  }
  if (!doc.is_object()) fail_file(path, "expected a JSON object at the top level");
  Transforms t;
  if (!doc.contains("frames") || !doc["frames"].is_array()) fail_file(path, "missing array 'frames'");
  // The camera in pixels: the first frame's keys over the file's (every frame must agree).
  const json first = camera_keys(doc, doc["frames"].empty() ? json::object() : doc["frames"][0]);
  if (!first.empty()) t.pixels = pixel_camera(path, first, "");
  if (!t.pixels) {
    if (!doc.contains("camera_angle_x") || !doc["camera_angle_x"].is_number())
      fail_file(path, "missing number 'camera_angle_x' (or the camera in pixels: 'fl_x', 'fl_y', 'cx', 'cy')");
    t.camera_angle_x = doc["camera_angle_x"].get<double>();
    if (!(t.camera_angle_x > 0 && t.camera_angle_x < M_PI)) fail_file(path, "'camera_angle_x' must lie in (0, pi)");
  }
  t.distortion = read_distortion(path, doc, doc["frames"].empty() ? json::object() : doc["frames"][0], "");
  for (const char* key : {"w", "h"}) {
    if (!doc.contains(key)) continue;
    if (!doc[key].is_number() || !(doc[key].get<double>() >= 1))
      fail_file(path, std::string("'") + key + "' must be a positive number");
    if (doc[key].get<double>() > kMaxTransformsImageSide)  // also keeps the cast to int defined
      fail_file(path, std::string("'") + key + "' is " + doc[key].dump() + ", above the largest image side of " +
                          std::to_string(kMaxTransformsImageSide) + " px");
    (key[0] == 'w' ? t.width : t.height) = static_cast<int>(doc[key].get<double>());
  }
  size_t index = 0;
  for (const json& f : doc["frames"]) {
    std::string where = "frames[" + std::to_string(index++) + "]";
    if (!f.is_object() || !f.contains("file_path") || !f["file_path"].is_string())
      fail_file(path, where + ": missing string 'file_path'");
    if (!f.contains("transform_matrix") || !f["transform_matrix"].is_array() || f["transform_matrix"].size() != 4)
      fail_file(path, where + ": 'transform_matrix' must be a 4x4 array");
    if (read_distortion(path, doc, f, where + ": ") != t.distortion)
      fail_file(path, where + ": its lens distortion (k1, k2, k3, p1, p2) differs from the others'; splatpose takes "
                              "one camera for all frames");
    if (f.contains("fl_x") || f.contains("fl_y") || f.contains("cx") || f.contains("cy")) {
      const PixelCamera own = pixel_camera(path, camera_keys(doc, f), where + ": ");
      if (!t.pixels || own.fx != t.pixels->fx || own.fy != t.pixels->fy || own.cx != t.pixels->cx || own.cy != t.pixels->cy)
        fail_file(path, where + ": its camera (fl_x, fl_y, cx, cy) differs from the others'; splatpose takes one camera "
                                "for all frames");
    }
    TransformsFrame frame;
    frame.file_path = f["file_path"].get<std::string>();
    for (int r = 0; r < 4; ++r) {
      const json& row = f["transform_matrix"][r];
      if (!row.is_array() || row.size() != 4) fail_file(path, where + ": 'transform_matrix' must be a 4x4 array");
      for (int c = 0; c < 4; ++c) {
        if (!row[c].is_number()) fail_file(path, where + ": 'transform_matrix' holds a non-number");
        frame.c2w_blender(r, c) = row[c].get<double>();
      }
    }
    if (!frame.c2w_blender.allFinite()) fail_file(path, where + ": 'transform_matrix' is not finite");
    Eigen::Matrix3d r = frame.c2w_blender.topLeftCorner<3, 3>();
    if ((r.transpose() * r - Eigen::Matrix3d::Identity()).norm() > 1e-3)
      fail_file(path, where + ": 'transform_matrix' rotation is not orthonormal");
    // Orthonormal with determinant -1 is a mirror: no camera sees the world that way.
    if (r.determinant() < 0) fail_file(path, where + ": 'transform_matrix' is a reflection (determinant -1), not a rotation");
    if ((frame.c2w_blender.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).norm() > 1e-6)
      fail_file(path, where + ": 'transform_matrix' last row must be 0 0 0 1");
    t.frames.push_back(std::move(frame));
  }
  if (t.frames.empty()) fail_file(path, "'frames' is empty");
  return t;
}

void write_transforms(const fs::path& path, const Transforms& t) {
  json doc;
  if (t.pixels) {
    doc["fl_x"] = t.pixels->fx;
    doc["fl_y"] = t.pixels->fy;
    if (t.pixels->cx) doc["cx"] = *t.pixels->cx;
    if (t.pixels->cy) doc["cy"] = *t.pixels->cy;
  } else {
    doc["camera_angle_x"] = t.camera_angle_x;
  }
  if (t.distortion.any())
    for (const auto& [key, value] : {std::pair<const char*, double>{"k1", t.distortion.k1}, {"k2", t.distortion.k2},
                                     {"k3", t.distortion.k3}, {"p1", t.distortion.p1}, {"p2", t.distortion.p2}})
      doc[key] = value;
  if (t.width) doc["w"] = *t.width;
  if (t.height) doc["h"] = *t.height;
  doc["frames"] = json::array();
  for (const TransformsFrame& f : t.frames) {
    json m = json::array();
    for (int r = 0; r < 4; ++r) m.push_back({f.c2w_blender(r, 0), f.c2w_blender(r, 1), f.c2w_blender(r, 2), f.c2w_blender(r, 3)});
    doc["frames"].push_back({{"file_path", f.file_path}, {"transform_matrix", m}});
  }
  write_text_atomically(path, doc.dump(2) + "\n");
}

}  // namespace splatpose
