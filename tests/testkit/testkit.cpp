#include "testkit/testkit.hpp"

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
#include <fstream>
#include <stdexcept>
#include <memory>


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

}  // namespace splatpose::testkit
