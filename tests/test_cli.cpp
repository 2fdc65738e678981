// The command-line contract: exit codes, one-line errors, devices --json, inspect.
#include <fstream>
#include <nlohmann/json.hpp>

#include "engine/dataset/image.hpp"
#include "engine/dataset/transforms.hpp"
#include "testkit/testkit.hpp"

using namespace splatpose;
using testkit::run_cli;
namespace fs = std::filesystem;

namespace {

int count_lines(const std::string& s) { return int(std::count(s.begin(), s.end(), '\n')); }

TEST(Cli, HelpAndUsageErrors) {
  EXPECT_EQ(run_cli({"--help"}).exit_code, 0);
  EXPECT_EQ(run_cli({"devices", "--help"}).exit_code, 0);
  EXPECT_EQ(run_cli({}).exit_code, 2);
  EXPECT_EQ(run_cli({"no-such-verb"}).exit_code, 2);
  EXPECT_EQ(run_cli({"devices", "--no-such-flag"}).exit_code, 2);
  EXPECT_EQ(run_cli({"inspect"}).exit_code, 2) << "missing --data";
}

// --help shows defaults from the option variables; the train schedule's come from the preset.
TEST(Cli, HelpShowsDefaults) {
  const auto detect = run_cli({"detect", "--help"});
  EXPECT_EQ(detect.exit_code, 0);
  EXPECT_NE(detect.output.find("=15\n"), std::string::npos) << detect.output;         // --top-k
  EXPECT_NE(detect.output.find("=inprocess\n"), std::string::npos) << detect.output;  // --localizer
  const auto train = run_cli({"train", "--help"});
  EXPECT_NE(train.output.find("--iterations INT:INT in [1 - 1000000]=by --preset"), std::string::npos) << train.output;
  EXPECT_NE(train.output.find("--threshold-margin FLOAT:FLOAT in [1 - 100]=1.25"), std::string::npos) << train.output;
}

TEST(Cli, VersionAndGlobalOptionsAfterTheVerb) {
  const auto v = run_cli({"--version"});
  EXPECT_EQ(v.exit_code, 0) << v.output;
  EXPECT_EQ(v.output.rfind("splatpose ", 0), 0u) << v.output;
  EXPECT_NE(v.output.find("(the pinned conversion)"), std::string::npos) << v.output;
  // Global options go before or after the verb.
  const auto after = run_cli({"devices", "--json", "--quiet", "--log-level", "warn"});
  EXPECT_EQ(after.exit_code, 0) << after.output;
  EXPECT_EQ(run_cli({"devices", "--no-such-flag"}).exit_code, 2) << "unknown options are still refused";
}

TEST(Cli, DevicesJsonNamesSubgroupSizeAndFloatAtomics) {
  auto r = run_cli({"devices", "--json"});
  ASSERT_EQ(r.exit_code, 0) << r.output;
  auto j = nlohmann::json::parse(r.output);
  ASSERT_FALSE(j["devices"].empty());
  for (const auto& d : j["devices"]) {
    EXPECT_TRUE(d["name"].is_string());
    EXPECT_GT(d["subgroup_size"].get<int>(), 0);
    EXPECT_TRUE(d["float_atomics"]["buffer_add_f32"].is_boolean());
    EXPECT_TRUE(d["float_atomics"]["shared_add_f32"].is_boolean());
    if (d["driver"] == "llvmpipe") {
      EXPECT_EQ(d["subgroup_size"], 8);
    }
  }
}

TEST(Cli, NoVulkanDeviceIsOneLineError) {
  // Point the loader at a driver manifest that does not exist.
  auto r = run_cli({"devices"}, 60);
  ASSERT_EQ(r.exit_code, 0);
  std::string cmd = std::string("VK_DRIVER_FILES=/nonexistent.json VK_ICD_FILENAMES=/nonexistent.json ") +
                    SPLATPOSE_CLI + " devices 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  char buf[512];
  while (fgets(buf, sizeof buf, p)) out += buf;
  int status = pclose(p);
  EXPECT_EQ(WEXITSTATUS(status), 1) << out;
  EXPECT_NE(out.find("splatpose: error: no Vulkan"), std::string::npos) << out;
  EXPECT_EQ(count_lines(out), 1) << out;
}

TEST(Cli, UnknownDeviceIsOneLineError) {
  auto r = run_cli({"--device", "no-such-gpu", "devices"});
  EXPECT_EQ(r.exit_code, 1);
  EXPECT_NE(r.output.find("no-such-gpu"), std::string::npos) << r.output;
  EXPECT_EQ(count_lines(r.output), 1) << r.output;
}

// Every verb of the contract is in --help, in the contract's order, and takes --help.
TEST(Cli, HelpListsEveryVerbInTheContractsOrder) {
  const std::string help = run_cli({"--help"}).output;
  std::size_t last = 0;
  for (const char* verb : {"devices", "synth", "train", "render", "localize", "detect", "eval", "features", "bench",
                           "serve", "inspect"}) {
    const std::size_t at = help.find(std::string("  ") + verb + " ");
    ASSERT_NE(at, std::string::npos) << verb << " missing from --help:\n" << help;
    EXPECT_GT(at, last) << verb << " out of order in --help:\n" << help;
    last = at;
    const auto r = run_cli({verb, "--help"});
    EXPECT_EQ(r.exit_code, 0) << verb << ": " << r.output;
    EXPECT_NE(r.output.find("Usage"), std::string::npos) << verb << ": " << r.output;
  }
}

TEST(Cli, InspectReportsBadInputInOneLine) {
  fs::path root = testkit::temp_dir("obj");
  Transforms t;
  t.camera_angle_x = 0.69;
  for (int i = 0; i < 2; ++i) {
    t.frames.push_back({"train/good/" + std::to_string(i), Eigen::Matrix4d::Identity()});
    write_png(root / "train/good" / (std::to_string(i) + ".png"), Image(16, 16, 3, 0.5f));
  }
  write_transforms(root / "transforms.json", t);
  auto ok = run_cli({"inspect", "--data", root.string()});
  ASSERT_EQ(ok.exit_code, 0) << ok.output;
  EXPECT_NE(ok.output.find("2 reference views"), std::string::npos) << ok.output;

  std::ofstream(root / "train/good/1.png", std::ios::binary) << "\x89PNG\r\n\x1a\n garbage";
  auto bad = run_cli({"inspect", "--data", root.string()});
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.output.find("train/good/1.png"), std::string::npos) << bad.output;
  EXPECT_EQ(count_lines(bad.output), 1) << bad.output;

  std::ofstream(root / "transforms.json") << "{\"camera_angle_x\": 0.69, \"frames\": [";
  bad = run_cli({"inspect", "--data", root.string()});
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.output.find("transforms.json: invalid JSON"), std::string::npos) << bad.output;
  EXPECT_EQ(count_lines(bad.output), 1) << bad.output;
}

}  // namespace
