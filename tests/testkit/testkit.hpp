#pragma once
// Test helpers: the shared Vulkan context (validation layer on; any message fails the
// test), per-test temporary directories, and running the CLI binary.
#include <gtest/gtest.h>

#include <cstdint>
#include <filesystem>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "engine/dataset/camera.hpp"
#include "engine/dataset/distortion.hpp"
#include "engine/dataset/image.hpp"
#include "engine/dataset/madsim.hpp"
#include "engine/vk/context.hpp"

namespace splatpose::testkit {

// One validated context per test process (device creation is slow on lavapipe).
gpu::Context& context();

// Fixture for device tests: fails the test if the validation layer said anything.
class DeviceTest : public ::testing::Test {
 protected:
  void SetUp() override;
  void TearDown() override;
  gpu::Context& ctx() { return context(); }
};

// Fresh empty directory under the build tree's test scratch area, removed at exit of the test.
std::filesystem::path temp_dir(const std::string& name);

// The pid of a process that has exited (forked, reaped): what a run killed by kill -9
// leaves in the names of its temporary files.
int dead_pid();

struct CliResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr together
};
// Runs the splatpose binary with `args` (shell-quoted here) and a time limit in seconds.
CliResult run_cli(const std::vector<std::string>& args, int timeout_s = 120);

// While alive, files this process and its children write stop growing at `bytes` (the
// soft RLIMIT_FSIZE; SIGXFSZ ignored, so a write past it fails with EFBIG as one to a
// full disk fails with ENOSPC). Restores both on destruction.
class FileSizeLimit {
 public:
  explicit FileSizeLimit(std::uint64_t bytes);
  ~FileSizeLimit();
  FileSizeLimit(const FileSizeLimit&) = delete;
  FileSizeLimit& operator=(const FileSizeLimit&) = delete;

 private:
  std::uint64_t old_soft_ = 0;
  void (*old_handler_)(int) = nullptr;
};

// A fixture directory made once per build of `binary` and shared by every test process
// (ctest runs each test in its own): under a file lock, the first caller removes older
// "<name>-*" directories and runs make(dir); later callers get the finished directory.
// A make() that throws leaves no finished directory, so the next caller tries again.
std::filesystem::path shared_once(const std::string& name, const std::filesystem::path& binary,
                                  const std::function<void(const std::filesystem::path&)>& make);

// Files below `dir`, relative, sorted (to check that a failed run left nothing behind).
std::vector<std::string> list_files(const std::filesystem::path& dir);

// PSNR of a against b for values in [0, 1] (mean over every element); 200 dB when equal.
double psnr(const std::vector<float>& a, const std::vector<float>& b);

// The render tests' pinhole: principal point centred, half width at tan 0.55 (their random
// scenes fill tan 0.5-0.6, so some Gaussians sit at and beyond the border).
Intrinsics camera_for(int width, int height);

// `object`'s references written as a COLMAP sparse model in `dir` (as colmap writes it,
// text or binary, with one 2D point per image), their images copied to root/images:
// camera `model` (COLMAP's name and model id) with `params`.
void write_colmap_model(const MadSimObject& object, const std::filesystem::path& dir, const std::string& model,
                        int model_id, const std::vector<double>& params, bool binary);

// OpenCV's camera matrix for `k` (its pixel centres sit at integers, ours at +0.5) and
// its coefficient vector (k1 k2 p1 p2 k3) for `d`.
cv::Mat opencv_camera(const Intrinsics& k);
cv::Mat opencv_coefficients(const Distortion& d);
// What the lens `d` makes of the pinhole image `in` of camera `k`: each distorted pixel
// takes the pinhole point OpenCV's undistortPoints finds for it (the inverse of the
// model), bilinear. The independent reference the undistortion is tested against.
Image distort_with_opencv(const Image& in, const Intrinsics& k, const Distortion& d);

}  // namespace splatpose::testkit
