#include "engine/dataset/madsim.hpp"

#include <algorithm>
#include <cmath>

#include "engine/core/error.hpp"
#include "engine/dataset/image.hpp"
#include "engine/dataset/colmap_model.hpp"
#include "engine/dataset/transforms.hpp"

namespace splatpose {
namespace fs = std::filesystem;

// transforms.json file_path may be "train/good/3", "./train/good/3.png", ...
static fs::path resolve_frame_path(const fs::path& root, const std::string& file_path, size_t index) {
  fs::path p = root / file_path;
  std::error_code ec;
  if (fs::is_regular_file(p, ec)) return p.lexically_normal();
  for (const char* ext : {".png", ".jpg", ".jpeg", ".tif", ".tiff"}) {  // NeRF-style paths without one
    fs::path with = p;
    with += ext;
    if (fs::is_regular_file(with, ec)) return with.lexically_normal();
  }
  fs::path with_png = p;
  with_png += ".png";
  fs::path madsim = root / "train" / "good" / (std::to_string(index) + ".png");
  if (fs::is_regular_file(madsim, ec)) return madsim;
  fail_file(with_png, "reference image not found (frame " + std::to_string(index) + " of transforms)");
}

// Natural order so that 2.png comes before 10.png.
static bool natural_less(const fs::path& a, const fs::path& b) {
  auto key = [](const fs::path& p) {
    std::string s = p.stem().string();
    bool numeric = !s.empty() && std::all_of(s.begin(), s.end(), ::isdigit);
    return std::make_tuple(p.parent_path().string(), !numeric, numeric ? std::stol(s) : 0L, s);
  };
  return key(a) < key(b);
}

std::optional<fs::path> poses_source(const fs::path& root, const std::string& transforms_file) {
  std::error_code ec;
  for (const fs::path& f : {root / transforms_file, root / "transforms_train.json"})
    if (fs::exists(f, ec)) return f;
  return find_colmap_model(root);
}

MadSimObject open_madsim(const fs::path& root_in, const LoadOptions& options) {
  std::error_code ec;
  if (!fs::is_directory(root_in, ec)) fail_file(root_in, "object directory not found");
  MadSimObject obj;
  obj.root = fs::absolute(root_in).lexically_normal();
  obj.object_name = (obj.root.filename().empty() ? obj.root.parent_path() : obj.root).filename().string();

  const std::optional<fs::path> source = poses_source(obj.root, options.transforms_file);
  // None: read_transforms says the transforms file is missing.
  fs::path tf_path = source.value_or(obj.root / options.transforms_file);
  Transforms tf;
  std::optional<fs::path> colmap_cameras;  // where the camera's size came from, for a COLMAP model
  if (fs::is_directory(tf_path, ec)) {
    const ColmapModel model = read_colmap_model(tf_path);
    tf = transforms_from_colmap(model);
    tf_path = model.images_file;
    colmap_cameras = model.cameras_file;
  } else {
    tf = read_transforms(tf_path);
  }
  obj.poses_file = tf_path;

  for (size_t i = 0; i < tf.frames.size(); ++i) {
    ReferenceView v;
    v.image_path = resolve_frame_path(obj.root, tf.frames[i].file_path, i);
    v.name = fs::relative(v.image_path, obj.root).generic_string();
    v.cam_from_world = tf.frames[i].pose();
    obj.references.push_back(std::move(v));
  }

  // Header of `p`, checked against the first image's size.
  auto check_size = [&](const fs::path& p) {
    const ImageShape shape = read_image_shape(p);
    const int w = shape.width, h = shape.height;
    if (obj.file_width == 0) {
      obj.file_width = w;
      obj.file_height = h;
    } else if (w != obj.file_width || h != obj.file_height) {
      fail_file(p, "image is " + std::to_string(w) + "x" + std::to_string(h) + ", its siblings are " +
                       std::to_string(obj.file_width) + "x" + std::to_string(obj.file_height));
    }
    return shape;
  };
  for (const ReferenceView& v : obj.references) check_size(v.image_path);

  fs::path test_dir = obj.root / "test";
  if (fs::is_directory(test_dir, ec)) {
    std::vector<fs::path> files;
    // MAD-Sim's queries are test/<type>/<n>.png. Files directly under test/ are another
    // layout's (NeRF-synthetic's test/r_<n>.png with its depth and normal maps), not queries.
    for (const auto& type : fs::directory_iterator(test_dir))
      if (type.is_directory())
        for (const auto& e : fs::directory_iterator(type.path()))
          if (e.is_regular_file() && is_image_file(e.path())) files.push_back(e.path());
    std::sort(files.begin(), files.end(), natural_less);
    for (const fs::path& f : files) {
      QueryImage q;
      q.image_path = f;
      q.name = fs::relative(f, obj.root).generic_string();
      q.type = f.parent_path().filename().string();
      const ImageShape query_shape = check_size(f);
      if (q.type != "good") {
        fs::path mask = obj.root / "ground_truth" / q.type / (f.stem().string() + "_mask.png");
        if (!fs::exists(mask, ec)) fail_file(mask, "ground-truth mask not found for " + q.name);
        const ImageShape m = read_image_shape(mask);
        const int mw = m.width, mh = m.height, qw = query_shape.width, qh = query_shape.height;
        if (mw != qw || mh != qh)
          fail_file(mask, "mask is " + std::to_string(mw) + "x" + std::to_string(mh) + ", its query is " +
                              std::to_string(qw) + "x" + std::to_string(qh));
        q.mask_path = mask;
      }
      obj.queries.push_back(std::move(q));
    }
  }

  if (colmap_cameras && (*tf.width != obj.file_width || *tf.height != obj.file_height))
    fail_file(*colmap_cameras, "the camera is " + std::to_string(*tf.width) + "x" + std::to_string(*tf.height) +
                                   ", the images are " + std::to_string(obj.file_width) + "x" +
                                   std::to_string(obj.file_height));
  if (tf.width && *tf.width != obj.file_width)
    fail_file(tf_path, "'w' is " + std::to_string(*tf.width) + " but the images are " + std::to_string(obj.file_width) + " px wide");
  if (tf.height && *tf.height != obj.file_height)
    fail_file(tf_path, "'h' is " + std::to_string(*tf.height) + " but the images are " + std::to_string(obj.file_height) +
                           " px high");
  obj.intrinsics = camera_of(tf, obj.file_width, obj.file_height);
  if (obj.intrinsics.cx >= obj.file_width || obj.intrinsics.cy >= obj.file_height)
    fail_file(tf_path, "the principal point (cx, cy) lies outside the " + std::to_string(obj.file_width) + "x" +
                           std::to_string(obj.file_height) + " images");
  obj.distortion = tf.distortion;
  if (const std::string problem = distortion_problem(obj.distortion, obj.intrinsics); !problem.empty())
    fail_file(tf_path, problem);
  return at_load_size(std::move(obj), options.size);
}

MadSimObject at_load_size(MadSimObject object, std::optional<int> size) {
  if (!size) {
    object.intrinsics = object.intrinsics.scaled_to(object.file_width, object.file_height);
    return object;
  }
  if (*size < 8) throw Error("--size must be at least 8 px");
  const double s = double(*size) / std::max(object.file_width, object.file_height);
  object.intrinsics = object.intrinsics.scaled_to(std::max(1, int(std::lround(object.file_width * s))),
                                                  std::max(1, int(std::lround(object.file_height * s))));
  return object;
}

Image load_rgb(const MadSimObject& object, const fs::path& image_path) {
  Image img = read_image(image_path);
  if (img.width != object.file_width || img.height != object.file_height)
    fail_file(image_path, "image is " + std::to_string(img.width) + "x" + std::to_string(img.height) +
                              ", expected " + std::to_string(object.file_width) + "x" + std::to_string(object.file_height));
  img = to_rgb_over(img, 1.0f);
  if (object.distortion.any())
    img = undistort(img, object.intrinsics.scaled_to(object.file_width, object.file_height), object.distortion);
  return resize_image(img, object.intrinsics.width, object.intrinsics.height);
}

Image read_mask(const MadSimObject& object, const QueryImage& query) {
  if (!query.mask_path) return Image();
  const Image m = read_image(*query.mask_path);
  if (!object.distortion.any()) return m;
  return undistort(m, object.intrinsics.scaled_to(m.width, m.height), object.distortion, /*nearest=*/true);
}

Image load_mask(const MadSimObject& object, const QueryImage& query) {
  const int w = object.intrinsics.width, h = object.intrinsics.height;
  Image out(w, h, 1, 0.0f);
  if (!query.mask_path) return out;
  const Image m = read_mask(object, query);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      int sx = std::min(m.width - 1, int((x + 0.5) * m.width / w));
      int sy = std::min(m.height - 1, int((y + 0.5) * m.height / h));
      out.at(x, y, 0) = m.at(sx, sy, 0) > 0.0f ? 1.0f : 0.0f;
    }
  return out;
}

}  // namespace splatpose
