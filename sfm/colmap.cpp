#include "sfm/colmap.hpp"

#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <deque>
#include <fstream>
#include <sstream>
#include <thread>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"

extern char** environ;

namespace splatpose::sfm {

namespace fs = std::filesystem;

static const char* kInstallHint = "install COLMAP with `sudo apt install colmap` (Debian/Ubuntu)";

std::string resolve_colmap(const std::string& binary) {
  if (binary.empty()) throw Error("colmap: no binary given; " + std::string(kInstallHint));
  if (binary.find('/') != std::string::npos) {
    if (::access(binary.c_str(), X_OK) != 0)
      fail_file(binary, std::string("COLMAP binary not found or not executable; ") + kInstallHint);
    return binary;
  }
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path ? path : "");
  std::string dir;
  while (std::getline(dirs, dir, ':')) {
    if (dir.empty()) continue;
    const fs::path candidate = fs::path(dir) / binary;
    std::error_code ec;
    if (fs::is_regular_file(candidate, ec) && ::access(candidate.c_str(), X_OK) == 0) return candidate.string();
  }
  throw Error(binary + ": COLMAP binary not found on PATH; " + kInstallHint);
}

std::string last_lines(const fs::path& file, int n) {
  std::ifstream in(file);
  std::deque<std::string> lines;
  std::string line;
  while (std::getline(in, line)) {
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
    if (line.empty()) continue;
    lines.push_back(line);
    if (int(lines.size()) > n) lines.pop_front();
  }
  std::string out;
  for (const std::string& l : lines) out += (out.empty() ? "" : " | ") + l;
  return out;
}

void run_colmap(const std::string& binary, const std::vector<std::string>& args, const fs::path& log, int timeout_s,
                const std::atomic<bool>* stop) {
  std::string command = binary;
  for (const std::string& a : args) command += " " + a;
  {
    std::ofstream out(log, std::ios::app);
    if (!out) fail_file(log, "cannot open the COLMAP log for writing");
    out << "$ " << command << "\n";
  }
  std::vector<char*> argv;
  argv.push_back(const_cast<char*>(binary.c_str()));
  for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);

  posix_spawn_file_actions_t actions;
  posix_spawnattr_t attr;
  posix_spawn_file_actions_init(&actions);
  posix_spawnattr_init(&attr);
  posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
  posix_spawn_file_actions_addopen(&actions, 1, log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  posix_spawn_file_actions_adddup2(&actions, 1, 2);
  // Own process group, so a timeout kills COLMAP and anything it started.
  posix_spawnattr_setflags(&attr, POSIX_SPAWN_SETPGROUP);
  posix_spawnattr_setpgroup(&attr, 0);
  pid_t pid = -1;
  const int rc = posix_spawn(&pid, binary.c_str(), &actions, &attr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  posix_spawnattr_destroy(&attr);
  if (rc != 0) throw Error(binary + ": cannot start COLMAP (" + std::strerror(rc) + "); " + kInstallHint);

  const auto start = std::chrono::steady_clock::now();
  int status = 0;
  for (;;) {
    const pid_t r = ::waitpid(pid, &status, WNOHANG);
    if (r == pid) break;
    if (r < 0 && errno != EINTR) throw Error("waitpid failed for: " + command);
    if (stop && stop->load()) {
      ::kill(-pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      throw Error("interrupted while COLMAP ran: " + command);
    }
    if (std::chrono::steady_clock::now() - start > std::chrono::seconds(timeout_s)) {
      ::kill(-pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      throw Error("COLMAP timed out after " + std::to_string(timeout_s) + " s: " + command + " (log " + log.string() +
                  ": " + last_lines(log, 3) + ")");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) return;
  const std::string why = WIFEXITED(status) ? "exit " + std::to_string(WEXITSTATUS(status))
                                            : "signal " + std::to_string(WTERMSIG(status));
  throw Error("COLMAP failed (" + why + "): " + command + " (log " + log.string() + ": " + last_lines(log, 4) + ")");
}

// ---------------------------------------------------------------------------------------
// Database

ColmapDatabase::ColmapDatabase(const fs::path& path) : path_(path) {
  if (sqlite3_open_v2(path.c_str(), &db_, SQLITE_OPEN_READWRITE, nullptr) != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "cannot open";
    sqlite3_close(db_);
    db_ = nullptr;
    fail_file(path, "cannot open the COLMAP database: " + msg);
  }
}

ColmapDatabase::~ColmapDatabase() { sqlite3_close(db_); }

void ColmapDatabase::exec(const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    const std::string msg = err ? err : "sqlite error";
    sqlite3_free(err);
    fail_file(path_, msg);
  }
}

void ColmapDatabase::begin() { exec("BEGIN TRANSACTION"); }
void ColmapDatabase::commit() { exec("COMMIT"); }

namespace {
struct Statement {
  sqlite3_stmt* s = nullptr;
  Statement(sqlite3* db, const fs::path& path, const char* sql) {
    if (sqlite3_prepare_v2(db, sql, -1, &s, nullptr) != SQLITE_OK) fail_file(path, sqlite3_errmsg(db));
  }
  ~Statement() { sqlite3_finalize(s); }
  void step(sqlite3* db, const fs::path& path) {
    if (sqlite3_step(s) != SQLITE_DONE) fail_file(path, sqlite3_errmsg(db));
  }
};
constexpr std::int64_t kMaxImageId = 2147483647;
std::int64_t pair_id(int a, int b) {
  if (a > b) std::swap(a, b);
  return std::int64_t(a) * kMaxImageId + b;
}
}  // namespace

void ColmapDatabase::add_pinhole_camera(int camera_id, const Intrinsics& k) {
  Statement st(db_, path_, "INSERT INTO cameras VALUES (?, 1, ?, ?, ?, 1)");  // model 1 = PINHOLE
  const double params[4] = {k.fx, k.fy, k.cx, k.cy};
  sqlite3_bind_int64(st.s, 1, camera_id);
  sqlite3_bind_int64(st.s, 2, k.width);
  sqlite3_bind_int64(st.s, 3, k.height);
  sqlite3_bind_blob(st.s, 4, params, sizeof(params), SQLITE_TRANSIENT);
  st.step(db_, path_);
}

void ColmapDatabase::add_image(int image_id, const std::string& name, int camera_id) {
  Statement st(db_, path_, "INSERT INTO images (image_id, name, camera_id) VALUES (?, ?, ?)");
  sqlite3_bind_int64(st.s, 1, image_id);
  sqlite3_bind_text(st.s, 2, name.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_int64(st.s, 3, camera_id);
  st.step(db_, path_);
}

void ColmapDatabase::add_features(int image_id, const std::vector<Eigen::Vector2f>& xy, const std::vector<float>& scale,
                                  const std::vector<float>& orientation, const cv::Mat& descriptors_u8) {
  const size_t n = xy.size();
  std::vector<float> kp(n * 4);
  for (size_t i = 0; i < n; ++i) {
    kp[4 * i] = xy[i].x();
    kp[4 * i + 1] = xy[i].y();
    kp[4 * i + 2] = scale[i];
    kp[4 * i + 3] = orientation[i];
  }
  {
    Statement st(db_, path_, "INSERT INTO keypoints VALUES (?, ?, 4, ?)");
    sqlite3_bind_int64(st.s, 1, image_id);
    sqlite3_bind_int64(st.s, 2, std::int64_t(n));
    sqlite3_bind_blob(st.s, 3, kp.data(), int(kp.size() * sizeof(float)), SQLITE_TRANSIENT);
    st.step(db_, path_);
  }
  cv::Mat d = descriptors_u8.isContinuous() ? descriptors_u8 : descriptors_u8.clone();
  Statement st(db_, path_, "INSERT INTO descriptors VALUES (?, ?, 128, ?)");
  sqlite3_bind_int64(st.s, 1, image_id);
  sqlite3_bind_int64(st.s, 2, std::int64_t(n));
  sqlite3_bind_blob(st.s, 3, d.data, int(n * 128), SQLITE_TRANSIENT);
  st.step(db_, path_);
}

void ColmapDatabase::add_matches(int a, int b, const std::vector<std::pair<std::uint32_t, std::uint32_t>>& matches) {
  std::vector<std::uint32_t> data(matches.size() * 2);
  for (size_t i = 0; i < matches.size(); ++i) {
    // COLMAP stores the columns in image-id order.
    data[2 * i] = a < b ? matches[i].first : matches[i].second;
    data[2 * i + 1] = a < b ? matches[i].second : matches[i].first;
  }
  Statement st(db_, path_, "INSERT INTO matches VALUES (?, ?, 2, ?)");
  sqlite3_bind_int64(st.s, 1, pair_id(a, b));
  sqlite3_bind_int64(st.s, 2, std::int64_t(matches.size()));
  sqlite3_bind_blob(st.s, 3, data.data(), int(data.size() * sizeof(std::uint32_t)), SQLITE_TRANSIENT);
  st.step(db_, path_);
}

std::map<int, std::string> ColmapDatabase::image_names() const {
  Statement st(db_, path_, "SELECT image_id, name FROM images");
  std::map<int, std::string> names;
  int rc;
  while ((rc = sqlite3_step(st.s)) == SQLITE_ROW) {
    const unsigned char* text = sqlite3_column_text(st.s, 1);
    names[sqlite3_column_int(st.s, 0)] = text ? reinterpret_cast<const char*>(text) : "";
  }
  if (rc != SQLITE_DONE) fail_file(path_, sqlite3_errmsg(db_));
  return names;
}

std::string colmap_image_name(int image_id, const std::string& name) {
  const bool safe = !name.empty() && std::none_of(name.begin(), name.end(), [](char c) {
    return static_cast<unsigned char>(c) <= ' ' || c == 0x7f;
  });
  return safe ? name : "reference-" + std::to_string(image_id) + ".png";
}

std::pair<size_t, size_t> ColmapDatabase::verified_pairs() const {
  Statement st(db_, path_, "SELECT COUNT(*), COALESCE(SUM(rows), 0) FROM two_view_geometries WHERE rows > 0");
  if (sqlite3_step(st.s) != SQLITE_ROW) fail_file(path_, sqlite3_errmsg(db_));
  return {size_t(sqlite3_column_int64(st.s, 0)), size_t(sqlite3_column_int64(st.s, 1))};
}

// ---------------------------------------------------------------------------------------
// Text model

void write_known_pose_model(const fs::path& dir, const Intrinsics& k, const std::vector<std::pair<int, std::string>>& images,
                            const std::vector<Pose>& poses) {
  std::ostringstream cams, imgs;
  cams.precision(17);
  imgs.precision(17);
  cams << "# Camera list with one line of data per camera:\n1 PINHOLE " << k.width << " " << k.height << " " << k.fx
       << " " << k.fy << " " << k.cx << " " << k.cy << "\n";
  imgs << "# IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n";
  for (size_t i = 0; i < images.size(); ++i) {
    const Eigen::Quaterniond q = poses[i].quaternion().normalized();
    const Eigen::Vector3d& t = poses[i].t;
    imgs << images[i].first << " " << q.w() << " " << q.x() << " " << q.y() << " " << q.z() << " " << t.x() << " "
         << t.y() << " " << t.z() << " 1 " << images[i].second << "\n\n";
  }
  write_text_atomically(dir / "cameras.txt", cams.str());
  write_text_atomically(dir / "images.txt", imgs.str());
  write_text_atomically(dir / "points3D.txt", "# 3D point list (empty: point_triangulator fills it)\n");
}

namespace {
// Whitespace-separated numbers of one line, parsed with strtod (images.txt holds ~10^6 of them).
std::vector<double> numbers(const std::string& line, const fs::path& file, size_t line_no) {
  std::vector<double> out;
  const char* p = line.c_str();
  const char* end = p + line.size();
  while (p < end) {
    while (p < end && (*p == ' ' || *p == '\t' || *p == '\r')) ++p;
    if (p >= end) break;
    char* next = nullptr;
    const double v = std::strtod(p, &next);
    if (next == p) fail_file(file, "line " + std::to_string(line_no) + ": not a number");
    out.push_back(v);
    p = next;
  }
  return out;
}
}  // namespace

std::map<int, ModelImage> read_model_images(const fs::path& file) {
  std::ifstream in(file);
  if (!in) fail_file(file, "missing or unreadable (not a COLMAP text model?)");
  std::map<int, ModelImage> images;
  std::string line;
  size_t line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty() || line[0] == '#') continue;
    std::istringstream head(line);
    ModelImage im;
    double q[4], t[3];
    int camera = 0;
    if (!(head >> im.image_id >> q[0] >> q[1] >> q[2] >> q[3] >> t[0] >> t[1] >> t[2] >> camera >> im.name))
      fail_file(file, "line " + std::to_string(line_no) + ": malformed image line");
    im.cam_from_world.R = Eigen::Quaterniond(q[0], q[1], q[2], q[3]).normalized().toRotationMatrix();
    im.cam_from_world.t = Eigen::Vector3d(t[0], t[1], t[2]);
    std::string pts;
    if (!std::getline(in, pts)) fail_file(file, "line " + std::to_string(line_no) + ": image without a points line");
    ++line_no;
    const std::vector<double> v = numbers(pts, file, line_no);
    if (v.size() % 3 != 0) fail_file(file, "line " + std::to_string(line_no) + ": points are not (x, y, id) triples");
    for (size_t i = 0; i < v.size(); i += 3) {
      im.xy.emplace_back(v[i], v[i + 1]);
      im.point_ids.push_back(std::int64_t(v[i + 2]));
    }
    images[im.image_id] = std::move(im);
  }
  return images;
}

std::vector<ModelPoint> read_model_points(const fs::path& file) {
  std::ifstream in(file);
  if (!in) fail_file(file, "missing or unreadable (not a COLMAP text model?)");
  std::vector<ModelPoint> points;
  std::string line;
  size_t line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (line.empty() || line[0] == '#') continue;
    const std::vector<double> v = numbers(line, file, line_no);
    if (v.size() < 8 || (v.size() - 8) % 2 != 0)
      fail_file(file, "line " + std::to_string(line_no) + ": malformed point line");
    ModelPoint p;
    p.id = std::int64_t(v[0]);
    p.xyz = Eigen::Vector3d(v[1], v[2], v[3]);
    p.rgb = Eigen::Vector3f(float(v[4] / 255.0), float(v[5] / 255.0), float(v[6] / 255.0));
    p.error = v[7];
    for (size_t i = 8; i < v.size(); i += 2) p.track.emplace_back(int(v[i]), int(v[i + 1]));
    if (!p.xyz.allFinite()) fail_file(file, "line " + std::to_string(line_no) + ": non-finite coordinates");
    points.push_back(std::move(p));
  }
  return points;
}

void write_model_points(const fs::path& file, const std::vector<ModelPoint>& points) {
  std::ostringstream out;
  out.precision(10);
  out << "# 3D point list with one line of data per point:\n"
         "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n"
      << "# Number of points: " << points.size() << "\n";
  for (const ModelPoint& p : points) {
    auto c = [](float v) { return int(std::lround(std::clamp(v, 0.0f, 1.0f) * 255.0f)); };
    out << p.id << " " << p.xyz.x() << " " << p.xyz.y() << " " << p.xyz.z() << " " << c(p.rgb.x()) << " "
        << c(p.rgb.y()) << " " << c(p.rgb.z()) << " " << p.error;
    for (const auto& [img, idx] : p.track) out << " " << img << " " << idx;
    out << "\n";
  }
  write_text_atomically(file, out.str());
}

}  // namespace splatpose::sfm
