#include "sfm/index.hpp"

#include <cstring>
#include <fstream>
#include <iterator>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "sfm/features.hpp"

namespace splatpose::sfm {

namespace fs = std::filesystem;

static constexpr char kMagic[8] = {'S', 'P', 'S', 'F', 'M', 'I', 'X', '1'};

namespace {
struct Writer {
  std::vector<std::uint8_t> bytes;
  void raw(const void* p, size_t n) {
    const auto* b = static_cast<const std::uint8_t*>(p);
    bytes.insert(bytes.end(), b, b + n);
  }
  template <class T>
  void put(const T& v) {
    raw(&v, sizeof(T));
  }
  void str(const std::string& s) {
    put(std::uint32_t(s.size()));
    raw(s.data(), s.size());
  }
};

struct Reader {
  const fs::path& file;
  const std::string& data;
  size_t pos = 0;
  void raw(void* p, size_t n) {
    if (n > data.size() - pos) fail_file(file, "truncated or corrupt localisation index");
    std::memcpy(p, data.data() + pos, n);
    pos += n;
  }
  template <class T>
  T get() {
    T v;
    raw(&v, sizeof(T));
    return v;
  }
  // A count that must fit in what is left of the file at `min_bytes` each.
  size_t count(size_t min_bytes) {
    const auto n = get<std::uint32_t>();
    if (min_bytes > 0 && n > (data.size() - pos) / min_bytes) fail_file(file, "corrupt localisation index (bad count)");
    return n;
  }
  std::string str() {
    std::string s(count(1), '\0');
    raw(s.data(), s.size());
    return s;
  }
};
}  // namespace

void write_index(const fs::path& file, const ReferenceIndex& index) {
  Writer w;
  w.raw(kMagic, sizeof(kMagic));
  const Intrinsics& k = index.intrinsics;
  w.put(std::int32_t(k.width));
  w.put(std::int32_t(k.height));
  for (double v : {k.fx, k.fy, k.cx, k.cy}) w.put(v);
  w.put(std::int32_t(index.max_features));
  w.put(std::uint32_t(index.xyz.size()));
  for (size_t i = 0; i < index.xyz.size(); ++i) {
    for (int c = 0; c < 3; ++c) w.put(index.xyz[i][c]);
    w.put(index.point_ids[i]);
  }
  w.put(std::uint32_t(index.references.size()));
  for (const IndexedReference& r : index.references) {
    w.str(r.name);
    w.put(std::int32_t(r.image_id));
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) w.put(r.cam_from_world.R(i, j));
    for (int i = 0; i < 3; ++i) w.put(r.cam_from_world.t[i]);
    w.put(std::uint32_t(r.global.size()));
    w.raw(r.global.data(), r.global.size() * sizeof(float));
    w.put(std::uint32_t(r.xy.size()));
    for (size_t i = 0; i < r.xy.size(); ++i) {
      w.put(r.xy[i].x());
      w.put(r.xy[i].y());
      w.put(r.keypoint[i]);
      w.put(r.point[i]);
    }
    const cv::Mat d = r.descriptors.isContinuous() ? r.descriptors : r.descriptors.clone();
    w.raw(d.data, r.xy.size() * 128);
  }
  write_file_atomically(file, w.bytes);
}

ReferenceIndex read_index(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  if (!in) fail_file(file, "missing or unreadable (not a splatpose sparse model?)");
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  Reader r{file, data};
  char magic[8];
  r.raw(magic, sizeof(magic));
  if (std::memcmp(magic, kMagic, sizeof(magic)) != 0) fail_file(file, "not a splatpose localisation index");
  ReferenceIndex index;
  Intrinsics& k = index.intrinsics;
  k.width = r.get<std::int32_t>();
  k.height = r.get<std::int32_t>();
  k.fx = r.get<double>();
  k.fy = r.get<double>();
  k.cx = r.get<double>();
  k.cy = r.get<double>();
  if (k.width <= 0 || k.height <= 0 || !(k.fx > 0) || !(k.fy > 0)) fail_file(file, "corrupt camera in localisation index");
  index.max_features = r.get<std::int32_t>();
  const size_t np = r.count(32);
  index.xyz.resize(np);
  index.point_ids.resize(np);
  for (size_t i = 0; i < np; ++i) {
    for (int c = 0; c < 3; ++c) index.xyz[i][c] = r.get<double>();
    index.point_ids[i] = r.get<std::int64_t>();
    if (!index.xyz[i].allFinite()) fail_file(file, "corrupt localisation index (non-finite point)");
  }
  const size_t nr = r.count(4);
  index.references.resize(nr);
  for (IndexedReference& ref : index.references) {
    ref.name = r.str();
    ref.image_id = r.get<std::int32_t>();
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) ref.cam_from_world.R(i, j) = r.get<double>();
    for (int i = 0; i < 3; ++i) ref.cam_from_world.t[i] = r.get<double>();
    const size_t ng = r.count(4);
    if (ng != size_t(kThumbSize)) fail_file(file, "corrupt localisation index (global descriptor size)");
    ref.global.resize(ng);
    r.raw(ref.global.data(), ng * sizeof(float));
    const size_t nk = r.count(16 + 128);
    ref.xy.resize(nk);
    ref.keypoint.resize(nk);
    ref.point.resize(nk);
    for (size_t i = 0; i < nk; ++i) {
      ref.xy[i].x() = r.get<float>();
      ref.xy[i].y() = r.get<float>();
      ref.keypoint[i] = r.get<std::int32_t>();
      ref.point[i] = r.get<std::int32_t>();
      if (ref.point[i] < 0 || size_t(ref.point[i]) >= np || ref.keypoint[i] < 0)
        fail_file(file, "corrupt localisation index (point reference out of range)");
    }
    ref.descriptors.create(int(nk), 128, CV_8U);
    if (nk > 0) r.raw(ref.descriptors.data, nk * 128);
  }
  if (r.pos != data.size()) fail_file(file, "corrupt localisation index (trailing bytes)");
  return index;
}

}  // namespace splatpose::sfm
