#include "engine/dataset/colmap_model.hpp"

#include <Eigen/Geometry>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <sstream>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"

namespace splatpose {

namespace fs = std::filesystem;

namespace {

struct ModelInfo {
  int id;
  const char* name;
  int params;
};
// COLMAP's camera models (src/colmap/sensor/models.h), by id.
constexpr ModelInfo kModels[] = {
    {0, "SIMPLE_PINHOLE", 3}, {1, "PINHOLE", 4},          {2, "SIMPLE_RADIAL", 4},        {3, "RADIAL", 5},
    {4, "OPENCV", 8},         {5, "OPENCV_FISHEYE", 8},   {6, "FULL_OPENCV", 12},         {7, "FOV", 5},
    {8, "SIMPLE_RADIAL_FISHEYE", 4}, {9, "RADIAL_FISHEYE", 5}, {10, "THIN_PRISM_FISHEYE", 12}};

const ModelInfo* model_by_name(const std::string& name) {
  for (const ModelInfo& m : kModels)
    if (name == m.name) return &m;
  return nullptr;
}

const ModelInfo* model_by_id(int id) {
  for (const ModelInfo& m : kModels)
    if (id == m.id) return &m;
  return nullptr;
}

// Little-endian fields of a binary model file, each read checked against its end.
class Reader {
 public:
  explicit Reader(const fs::path& path) : path_(path), data_(read_text_file(path)) {}
  template <class T>
  T get() {
    if (data_.size() - at_ < sizeof(T)) fail_file(path_, "truncated at byte " + std::to_string(at_));
    T v;
    std::memcpy(&v, data_.data() + at_, sizeof(T));
    at_ += sizeof(T);
    return v;
  }
  std::string name() {
    const std::size_t end = data_.find('\0', at_);
    if (end == std::string::npos) fail_file(path_, "truncated in an image name at byte " + std::to_string(at_));
    std::string s = data_.substr(at_, end - at_);
    at_ = end + 1;
    return s;
  }
  void skip(std::uint64_t bytes) {
    if (bytes > data_.size() - at_) fail_file(path_, "truncated at byte " + std::to_string(at_));
    at_ += bytes;
  }

 private:
  fs::path path_;
  std::string data_;
  std::size_t at_ = 0;
};

Pose pose_from(const fs::path& path, const std::string& image, const double q[4], const double t[3]) {
  for (int i = 0; i < 4; ++i)
    if (!std::isfinite(q[i])) fail_file(path, "image " + image + ": non-finite quaternion");
  for (int i = 0; i < 3; ++i)
    if (!std::isfinite(t[i])) fail_file(path, "image " + image + ": non-finite translation");
  const Eigen::Quaterniond quat(q[0], q[1], q[2], q[3]);
  if (quat.norm() < 1e-12) fail_file(path, "image " + image + ": zero quaternion");
  Pose p;
  p.R = quat.normalized().toRotationMatrix();
  p.t = Eigen::Vector3d(t[0], t[1], t[2]);
  return p;
}

void check_camera(const fs::path& path, const ColmapCamera& c) {
  const ModelInfo* m = model_by_name(c.model);
  if (!m) fail_file(path, "camera " + std::to_string(c.id) + ": unknown model " + c.model);
  if (int(c.params.size()) != m->params)
    fail_file(path, "camera " + std::to_string(c.id) + ": " + c.model + " takes " + std::to_string(m->params) +
                        " parameters, not " + std::to_string(c.params.size()));
  if (c.width <= 0 || c.height <= 0 || c.width > (1 << 20) || c.height > (1 << 20))
    fail_file(path, "camera " + std::to_string(c.id) + ": size " + std::to_string(c.width) + "x" +
                        std::to_string(c.height) + " out of range");
  for (double v : c.params)
    if (!std::isfinite(v)) fail_file(path, "camera " + std::to_string(c.id) + ": non-finite parameter");
}

std::vector<ColmapCamera> read_cameras_text(const fs::path& path) {
  std::istringstream in(read_text_file(path));
  std::vector<ColmapCamera> cameras;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#' || line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream f(line);
    ColmapCamera c;
    if (!(f >> c.id >> c.model >> c.width >> c.height)) fail_file(path, "ill-formed camera line: " + line);
    for (double v; f >> v;) c.params.push_back(v);
    check_camera(path, c);
    cameras.push_back(std::move(c));
  }
  return cameras;
}

std::vector<ColmapImage> read_images_text(const fs::path& path) {
  std::istringstream in(read_text_file(path));
  std::vector<ColmapImage> images;
  std::string line, points;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#' || line.find_first_not_of(" \t\r") == std::string::npos) continue;
    std::istringstream f(line);
    ColmapImage im;
    double q[4], t[3];
    if (!(f >> im.id >> q[0] >> q[1] >> q[2] >> q[3] >> t[0] >> t[1] >> t[2] >> im.camera_id))
      fail_file(path, "ill-formed image line: " + line);
    std::getline(f >> std::ws, im.name);
    while (!im.name.empty() && (im.name.back() == '\r' || im.name.back() == ' ')) im.name.pop_back();
    if (im.name.empty()) fail_file(path, "image " + std::to_string(im.id) + " has no name");
    im.cam_from_world = pose_from(path, im.name, q, t);
    images.push_back(std::move(im));
    std::getline(in, points);  // its 2D points, one line, possibly empty
  }
  return images;
}

// A binary model file: a uint64 count, then that many records, each read by `one`.
template <class T, class F>
std::vector<T> read_binary_records(const fs::path& path, F&& one) {
  Reader r(path);
  const std::uint64_t n = r.get<std::uint64_t>();
  std::vector<T> out;
  for (std::uint64_t i = 0; i < n; ++i) out.push_back(one(r));
  return out;
}

std::vector<ColmapCamera> read_cameras_binary(const fs::path& path) {
  return read_binary_records<ColmapCamera>(path, [&](Reader& r) {
    ColmapCamera c;
    c.id = int(r.get<std::uint32_t>());
    const int model_id = r.get<std::int32_t>();
    const ModelInfo* m = model_by_id(model_id);
    if (!m) fail_file(path, "camera " + std::to_string(c.id) + ": unknown model id " + std::to_string(model_id));
    c.model = m->name;
    const std::uint64_t w = r.get<std::uint64_t>(), h = r.get<std::uint64_t>();
    c.width = w > (1u << 20) ? -1 : int(w);
    c.height = h > (1u << 20) ? -1 : int(h);
    for (int p = 0; p < m->params; ++p) c.params.push_back(r.get<double>());
    check_camera(path, c);
    return c;
  });
}

std::vector<ColmapImage> read_images_binary(const fs::path& path) {
  return read_binary_records<ColmapImage>(path, [&](Reader& r) {
    ColmapImage im;
    im.id = int(r.get<std::uint32_t>());
    double q[4], t[3];
    for (double& v : q) v = r.get<double>();
    for (double& v : t) v = r.get<double>();
    im.camera_id = int(r.get<std::uint32_t>());
    im.name = r.name();
    if (im.name.empty()) fail_file(path, "image " + std::to_string(im.id) + " has no name");
    im.cam_from_world = pose_from(path, im.name, q, t);
    const std::uint64_t points = r.get<std::uint64_t>();
    if (points > (std::uint64_t(1) << 40)) fail_file(path, "image " + im.name + ": implausible point count");
    r.skip(points * 24);  // x, y (double) and the 3D point's id (int64)
    return im;
  });
}

}  // namespace

std::optional<fs::path> find_colmap_model(const fs::path& root) {
  std::error_code ec;
  for (const fs::path& dir : {root / "sparse" / "0", root / "sparse"})
    for (const char* cameras : {"cameras.txt", "cameras.bin"})
      if (fs::is_regular_file(dir / cameras, ec)) return dir;
  return std::nullopt;
}

ColmapModel read_colmap_model(const fs::path& dir) {
  std::error_code ec;
  ColmapModel model;
  const bool text = fs::is_regular_file(dir / "cameras.txt", ec);
  const fs::path cameras = model.cameras_file = dir / (text ? "cameras.txt" : "cameras.bin");
  model.images_file = dir / (text ? "images.txt" : "images.bin");
  if (!fs::is_regular_file(cameras, ec)) fail_file(cameras, "not found (a COLMAP sparse model has cameras and images)");
  if (!fs::is_regular_file(model.images_file, ec)) fail_file(model.images_file, "not found");
  model.cameras = text ? read_cameras_text(cameras) : read_cameras_binary(cameras);
  model.images = text ? read_images_text(model.images_file) : read_images_binary(model.images_file);
  if (model.cameras.empty()) fail_file(cameras, "no cameras");
  if (model.images.empty()) fail_file(model.images_file, "no registered images");
  for (const ColmapImage& im : model.images) {
    bool known = false;
    for (const ColmapCamera& c : model.cameras) known = known || c.id == im.camera_id;
    if (!known)
      fail_file(model.images_file, "image " + im.name + " names camera " + std::to_string(im.camera_id) +
                                       ", which cameras does not list");
  }
  return model;
}

Transforms transforms_from_colmap(const ColmapModel& model, const std::string& image_dir) {
  const fs::path& file = model.images_file;
  const ColmapCamera* first = nullptr;
  for (const ColmapImage& im : model.images) {
    const ColmapCamera* c = nullptr;
    for (const ColmapCamera& k : model.cameras)
      if (k.id == im.camera_id) c = &k;
    if (!first) first = c;
    else if (c->model != first->model || c->params != first->params || c->width != first->width ||
             c->height != first->height)
      fail_file(file, "image " + im.name + " has camera " + std::to_string(c->id) + ", unlike camera " +
                          std::to_string(first->id) + " of the others; splatpose takes one camera for all references");
  }
  const ColmapCamera& c = *first;
  // fx, fy, cx, cy and where the distortion parameters start, by model.
  const std::vector<double>& p = c.params;
  double fx = 0, fy = 0, cx = 0, cy = 0;
  std::size_t distortion_from = 0;
  if (c.model == "SIMPLE_PINHOLE" || c.model == "SIMPLE_RADIAL" || c.model == "RADIAL") {
    fx = fy = p[0];
    cx = p[1];
    cy = p[2];
    distortion_from = 3;
  } else if (c.model == "PINHOLE" || c.model == "OPENCV" || c.model == "FULL_OPENCV") {
    fx = p[0];
    fy = p[1];
    cx = p[2];
    cy = p[3];
    distortion_from = 4;
  } else {
    fail_file(file, "camera " + std::to_string(c.id) + " is " + c.model +
                        ", a fisheye or FOV model; splatpose takes pinhole images (colmap image_undistorter writes them)");
  }
  for (std::size_t i = distortion_from; i < p.size(); ++i)
    if (p[i] != 0)
      fail_file(file, "camera " + std::to_string(c.id) + " (" + c.model +
                          ") has lens distortion; undistort the images first (colmap image_undistorter writes a "
                          "PINHOLE model beside them)");
  if (!(fx > 0) || !(fy > 0)) fail_file(file, "camera " + std::to_string(c.id) + ": focal length must be positive");
  Transforms t;
  t.pixels = PixelCamera{fx, fy, cx, cy};
  t.width = c.width;
  t.height = c.height;
  for (const ColmapImage& im : model.images)
    t.frames.push_back({image_dir + "/" + im.name, blender_c2w_from_pose(im.cam_from_world)});
  return t;
}

}  // namespace splatpose
