#include "testkit/testkit.hpp"

#include <Eigen/Geometry>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include <fcntl.h>
#include <sys/file.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <memory>

#include "engine/core/atomic_file.hpp"


namespace splatpose::testkit {
namespace fs = std::filesystem;

gpu::Context& context() {
  static gpu::Context ctx(gpu::ContextOptions{"", /*validation=*/true});
  return ctx;
}

void DeviceTest::SetUp() { context().take_validation_messages(); }

void DeviceTest::TearDown() {
  std::vector<std::string> messages = context().take_validation_messages();
  std::string all;
  for (const std::string& m : messages) all += m + "\n";
  EXPECT_TRUE(messages.empty()) << "Vulkan validation layer reported:\n" << all;
}

fs::path temp_dir(const std::string& name) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string test = info ? std::string(info->test_suite_name()) + "." + info->name() : "global";
  fs::path dir = fs::path(SPLATPOSE_BINARY_DIR) / "test-scratch" / test / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

static std::string shell_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

CliResult run_cli(const std::vector<std::string>& args, int timeout_s) {
  std::string command = "timeout " + std::to_string(timeout_s) + " " + shell_quote(SPLATPOSE_CLI);
  for (const std::string& a : args) command += " " + shell_quote(a);
  command += " 2>&1";
  CliResult result;
  FILE* pipe = popen(command.c_str(), "r");
  if (!pipe) return result;
  std::array<char, 4096> chunk;
  size_t n;
  while ((n = fread(chunk.data(), 1, chunk.size(), pipe)) > 0) result.output.append(chunk.data(), n);
  int status = pclose(pipe);
  result.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return result;
}

int dead_pid() {
  const pid_t child = ::fork();
  if (child == 0) ::_exit(0);
  if (child < 0) throw std::runtime_error("fork failed");
  int status = 0;
  ::waitpid(child, &status, 0);
  return int(child);
}

FileSizeLimit::FileSizeLimit(std::uint64_t bytes) {
  rlimit r{};
  if (::getrlimit(RLIMIT_FSIZE, &r) != 0) throw std::runtime_error("getrlimit(RLIMIT_FSIZE) failed");
  old_soft_ = r.rlim_cur;
  old_handler_ = std::signal(SIGXFSZ, SIG_IGN);
  r.rlim_cur = bytes;
  if (::setrlimit(RLIMIT_FSIZE, &r) != 0) throw std::runtime_error("setrlimit(RLIMIT_FSIZE) failed");
}

FileSizeLimit::~FileSizeLimit() {
  rlimit r{};
  ::getrlimit(RLIMIT_FSIZE, &r);
  r.rlim_cur = old_soft_;
  ::setrlimit(RLIMIT_FSIZE, &r);
  std::signal(SIGXFSZ, old_handler_);
}

fs::path shared_once(const std::string& name, const fs::path& binary, const std::function<void(const fs::path&)>& make) {
  const fs::path scratch = fs::path(SPLATPOSE_BINARY_DIR) / "test-scratch";
  fs::create_directories(scratch);
  const auto stamp = fs::last_write_time(binary).time_since_epoch().count();
  const fs::path root = scratch / (name + "-" + std::to_string(stamp));
  const int fd = ::open((scratch / (name + ".lock")).c_str(), O_CREAT | O_RDWR, 0644);
  if (fd < 0) throw std::runtime_error("cannot open the lock of " + root.string());
  ::flock(fd, LOCK_EX);
  struct Unlock {
    int fd;
    ~Unlock() {
      ::flock(fd, LOCK_UN);
      ::close(fd);
    }
  } unlock{fd};
  if (!fs::exists(root / ".done")) {
    for (const auto& e : fs::directory_iterator(scratch))
      if (e.is_directory() && e.path().filename().string().rfind(name + "-", 0) == 0) fs::remove_all(e.path());
    fs::create_directories(root);
    make(root);
    std::ofstream(root / ".done") << "";
  }
  return root;
}

std::vector<std::string> list_files(const fs::path& dir) {
  std::vector<std::string> out;
  if (!fs::exists(dir)) return out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out.push_back(fs::relative(e.path(), dir).generic_string());
  std::sort(out.begin(), out.end());
  return out;
}

double psnr(const std::vector<float>& a, const std::vector<float>& b) {
  if (a.size() != b.size() || a.empty()) throw std::invalid_argument("testkit::psnr: sizes differ or empty");
  double se = 0;
  for (std::size_t i = 0; i < a.size(); ++i) se += (double(a[i]) - double(b[i])) * (double(a[i]) - double(b[i]));
  return se == 0 ? 200.0 : -10 * std::log10(se / double(a.size()));
}

Intrinsics camera_for(int width, int height) {
  return Intrinsics{width, height, 0.5 * width / 0.55, 0.5 * width / 0.55, 0.5 * width, 0.5 * height};
}

// COLMAP's binary model files, as colmap writes them (little-endian).
namespace {
template <class T>
void put(std::string& out, T v) {
  out.append(reinterpret_cast<const char*>(&v), sizeof(T));
}
}  // namespace

void write_colmap_model(const MadSimObject& object, const fs::path& dir, const std::string& model, int model_id,
                        const std::vector<double>& params, bool binary) {
  fs::create_directories(dir);
  const fs::path images = object.root / "images";
  fs::create_directories(images);
  std::ostringstream cams, ims;
  std::string cams_bin, ims_bin;
  cams << "# Camera list\n1 " << model << " " << object.file_width << " " << object.file_height;
  cams.precision(17);
  ims.precision(17);
  for (double p : params) cams << " " << p;
  cams << "\n";
  put<std::uint64_t>(cams_bin, 1);
  put<std::uint32_t>(cams_bin, 1);
  put<std::int32_t>(cams_bin, model_id);
  put<std::uint64_t>(cams_bin, std::uint64_t(object.file_width));
  put<std::uint64_t>(cams_bin, std::uint64_t(object.file_height));
  for (double p : params) put<double>(cams_bin, p);
  ims << "# Image list with two lines of data per image\n";
  put<std::uint64_t>(ims_bin, object.references.size());
  for (std::size_t i = 0; i < object.references.size(); ++i) {
    const ReferenceView& v = object.references[i];
    const std::string name = v.image_path.filename().string();
    fs::copy_file(v.image_path, images / name, fs::copy_options::overwrite_existing);
    const Eigen::Quaterniond q(v.cam_from_world.R);
    const Eigen::Vector3d& t = v.cam_from_world.t;
    ims << i + 1 << " " << q.w() << " " << q.x() << " " << q.y() << " " << q.z() << " " << t.x() << " " << t.y() << " "
        << t.z() << " 1 " << name << "\n" << (i == 0 ? "\n" : "12.5 3.5 -1\n");  // an empty points line first
    put<std::uint32_t>(ims_bin, std::uint32_t(i + 1));
    for (double c : {q.w(), q.x(), q.y(), q.z(), t.x(), t.y(), t.z()}) put<double>(ims_bin, c);
    put<std::uint32_t>(ims_bin, 1);
    ims_bin += name;
    ims_bin.push_back('\0');
    put<std::uint64_t>(ims_bin, 1);
    put<double>(ims_bin, 12.5);
    put<double>(ims_bin, 3.5);
    put<std::int64_t>(ims_bin, -1);
  }
  for (const char* f : {"cameras.txt", "images.txt", "cameras.bin", "images.bin"}) fs::remove(dir / f);
  if (binary) {
    write_text_atomically(dir / "cameras.bin", cams_bin);
    write_text_atomically(dir / "images.bin", ims_bin);
  } else {
    write_text_atomically(dir / "cameras.txt", cams.str());
    write_text_atomically(dir / "images.txt", ims.str());
  }
}

// OpenCV's camera matrix for ours: its pixel centres sit at integers, ours at +0.5.
cv::Mat opencv_camera(const Intrinsics& k) {
  return (cv::Mat_<double>(3, 3) << k.fx, 0, k.cx - 0.5, 0, k.fy, k.cy - 0.5, 0, 0, 1);
}
cv::Mat opencv_coefficients(const Distortion& d) { return (cv::Mat_<double>(1, 5) << d.k1, d.k2, d.p1, d.p2, d.k3); }

// What the lens `d` makes of the pinhole image `in`: each distorted pixel takes the pinhole
// point OpenCV's undistortPoints finds for it (the inverse of the model), bilinear.
Image distort_with_opencv(const Image& in, const Intrinsics& k, const Distortion& d) {
  std::vector<cv::Point2f> pixels;
  for (int y = 0; y < in.height; ++y)
    for (int x = 0; x < in.width; ++x) pixels.emplace_back(float(x), float(y));
  std::vector<cv::Point2f> pinhole;
  cv::undistortPoints(pixels, pinhole, opencv_camera(k), opencv_coefficients(d), cv::noArray(), opencv_camera(k),
                      cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 50, 1e-9));
  cv::Mat map_x(in.height, in.width, CV_32F), map_y(in.height, in.width, CV_32F);
  for (int i = 0; i < in.height * in.width; ++i) {
    map_x.at<float>(i / in.width, i % in.width) = pinhole[i].x;
    map_y.at<float>(i / in.width, i % in.width) = pinhole[i].y;
  }
  cv::Mat src(in.height, in.width, CV_32FC(in.channels), const_cast<float*>(in.pixels.data())), dst;
  cv::remap(src, dst, map_x, map_y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
  Image out(in.width, in.height, in.channels);
  std::memcpy(out.pixels.data(), dst.ptr<float>(), out.pixels.size() * sizeof(float));
  return out;
}

}  // namespace splatpose::testkit
