#include "testing/testing.hpp"

#include <sys/wait.h>

#include <algorithm>
#include <array>
#include <cstdio>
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

std::vector<std::string> list_files(const fs::path& dir) {
  std::vector<std::string> out;
  if (!fs::exists(dir)) return out;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) out.push_back(fs::relative(e.path(), dir).generic_string());
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace splatpose::testkit
