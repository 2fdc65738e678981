#pragma once
// Internal to sfm/: the COLMAP 3.8 CLI as a subprocess, its sqlite database, its text model.
#include <cstdint>
#include <atomic>
#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <Eigen/Core>
#include <opencv2/core.hpp>

#include "engine/dataset/camera.hpp"

struct sqlite3;

namespace splatpose::sfm {

// The binary as given (with a '/') or found on PATH; otherwise Error naming it and the fix.
std::string resolve_colmap(const std::string& binary);

// Runs `binary args...`, stdout and stderr appended to `log` (after a "$ command" line).
// Throws Error with the command and COLMAP's last lines on a non-zero exit, a signal, or when
// it runs longer than `timeout_s` (then the whole process group is killed). COLMAP runs in
// its own process group, so a terminal's Ctrl-C does not reach it: `stop` (set by the
// caller's signal handler) is polled instead, and kills it the same way.
void run_colmap(const std::string& binary, const std::vector<std::string>& args, const std::filesystem::path& log,
                int timeout_s, const std::atomic<bool>* stop = nullptr);

// The last `n` non-empty lines of a text file, joined with " | " (for one-line errors).
std::string last_lines(const std::filesystem::path& file, int n);

// A COLMAP database: created with `colmap database_creator` (so the schema is COLMAP's own),
// filled here with sqlite3 inside one transaction.
// The name COLMAP knows reference `image_id` (file name `name`) by: the file name itself,
// so that the model opens in COLMAP beside the images, unless it holds whitespace or a
// control character, on which COLMAP's pair lists and text models would split; then
// "reference-<id>.png". references.bin keeps the file names either way.
std::string colmap_image_name(int image_id, const std::string& name);

class ColmapDatabase {
 public:
  explicit ColmapDatabase(const std::filesystem::path& path);
  ~ColmapDatabase();
  ColmapDatabase(const ColmapDatabase&) = delete;
  ColmapDatabase& operator=(const ColmapDatabase&) = delete;

  void begin();
  void commit();
  void add_pinhole_camera(int camera_id, const Intrinsics& k);
  void add_image(int image_id, const std::string& name, int camera_id);
  // xy in continuous coordinates; COLMAP's 4-column layout (x, y, scale, orientation).
  void add_features(int image_id, const std::vector<Eigen::Vector2f>& xy, const std::vector<float>& scale,
                    const std::vector<float>& orientation, const cv::Mat& descriptors_u8);
  void add_matches(int image_id1, int image_id2, const std::vector<std::pair<std::uint32_t, std::uint32_t>>& matches);
  // Pairs COLMAP verified (two_view_geometries with inliers) and the inlier count over them.
  std::pair<std::size_t, std::size_t> verified_pairs() const;
  // image_id -> name, as stored.
  std::map<int, std::string> image_names() const;

 private:
  void exec(const std::string& sql);
  std::filesystem::path path_;
  sqlite3* db_ = nullptr;
};

// Text model (cameras.txt, images.txt, points3D.txt), the subset splatpose needs.
struct ModelImage {
  int image_id = 0;
  std::string name;
  Pose cam_from_world;
  std::vector<Eigen::Vector2d> xy;
  std::vector<std::int64_t> point_ids;  // -1 where not triangulated
};
struct ModelPoint {
  std::int64_t id = 0;
  Eigen::Vector3d xyz;
  Eigen::Vector3f rgb;  // [0, 1]
  double error = 0;
  std::vector<std::pair<int, int>> track;  // (image_id, point2D index)
};
// Known-pose input for point_triangulator: one PINHOLE camera (id 1), the images with their
// poses and empty observation lines, an empty points3D.txt.
void write_known_pose_model(const std::filesystem::path& dir, const Intrinsics& k,
                            const std::vector<std::pair<int, std::string>>& images, const std::vector<Pose>& poses);
std::map<int, ModelImage> read_model_images(const std::filesystem::path& images_txt);
std::vector<ModelPoint> read_model_points(const std::filesystem::path& points3d_txt);
void write_model_points(const std::filesystem::path& points3d_txt, const std::vector<ModelPoint>& points);

}  // namespace splatpose::sfm
