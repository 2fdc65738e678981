#include "engine/train/checkpoint.hpp"

#include <cstring>
#include <optional>
#include <fstream>

#include <nlohmann/json.hpp>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"
#include "engine/core/json_number.hpp"
#include "engine/splat/ply.hpp"

namespace splatpose::train {

namespace fs = std::filesystem;

namespace {
constexpr char kMagic[8] = {'S', 'P', 'T', 'R', 'A', 'I', 'N', '1'};
constexpr const char* kFormat = "splatpose-train-checkpoint";

std::string numbered(const char* stem, int iteration, const char* ext) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%s-%07d%s", stem, iteration, ext);
  return buf;
}
}  // namespace

void write_checkpoint(const fs::path& dir, const Checkpoint& c) {
  fs::create_directories(dir);
  const std::string model_name = numbered("model", c.iteration, ".ply");
  const std::string state_name = numbered("state", c.iteration, ".bin");
  splat::write_ply(dir / model_name, c.model);
  std::vector<std::uint8_t> bytes(sizeof kMagic + 8 + c.state.size() * sizeof(float));
  const std::uint64_t floats = c.state.size();
  std::memcpy(bytes.data(), kMagic, sizeof kMagic);
  std::memcpy(bytes.data() + sizeof kMagic, &floats, 8);
  if (!c.state.empty()) std::memcpy(bytes.data() + sizeof kMagic + 8, c.state.data(), c.state.size() * sizeof(float));
  write_file_atomically(dir / state_name, bytes);

  nlohmann::json j;
  j["format"] = kFormat;
  j["version"] = 1;
  j["iteration"] = c.iteration;
  j["seed"] = c.seed;
  j["gaussians"] = c.model.size();
  j["sh_degree"] = c.model.sh_degree;
  j["adam_steps"] = c.adam_steps;
  j["model"] = model_name;
  j["state"] = state_name;
  write_text_atomically(dir / "checkpoint.json", j.dump(2) + "\n");

  // Pairs of earlier iterations are no longer referenced.
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string name = e.path().filename().string();
    const bool ours = (name.rfind("model-", 0) == 0 && e.path().extension() == ".ply") ||
                      (name.rfind("state-", 0) == 0 && e.path().extension() == ".bin");
    if (ours && name != model_name && name != state_name) {
      std::error_code ec;
      fs::remove(e.path(), ec);
    }
  }
}

Checkpoint read_checkpoint(const fs::path& dir) {
  const fs::path json_path = dir / "checkpoint.json";
  if (!fs::exists(json_path)) fail_file(json_path, "no checkpoint to resume from");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(read_text_file(json_path));
  } catch (const nlohmann::json::exception& e) {
    fail_file(json_path, std::string("not valid JSON (") + e.what() + ")");
  }
  Checkpoint c;
  std::string model_name, state_name;
  std::optional<int> sh_degree;
  try {
    if (j.at("format").get<std::string>() != kFormat) fail_file(json_path, "not a splatpose training checkpoint");
    c.iteration = json_integer<int>(j.at("iteration"), json_path, "iteration");
    c.seed = json_integer<std::uint64_t>(j.at("seed"), json_path, "seed");
    const nlohmann::json& steps = j.at("adam_steps");
    if (!steps.is_array() || steps.size() != std::size_t(kAttributes))
      fail_file(json_path, "adam_steps must list " + std::to_string(kAttributes) + " step counts");
    for (std::size_t a = 0; a < std::size_t(kAttributes); ++a)
      c.adam_steps[a] = json_integer<int>(steps[a], json_path, "adam_steps[" + std::to_string(a) + "]");
    model_name = j.at("model").get<std::string>();
    state_name = j.at("state").get<std::string>();
    if (j.contains("sh_degree")) sh_degree = json_integer<int>(j["sh_degree"], json_path, "sh_degree");
  } catch (const nlohmann::json::exception& e) {
    fail_file(json_path, std::string("missing or ill-typed field (") + e.what() + ")");
  }
  if (c.iteration < 0) fail_file(json_path, "negative iteration");
  if (fs::path(model_name).filename() != model_name || fs::path(state_name).filename() != state_name)
    fail_file(json_path, "model and state must be file names inside the checkpoint folder");
  c.model = splat::read_ply(dir / model_name);
  if (sh_degree && *sh_degree != c.model.sh_degree)
    fail_file(dir / model_name, "SH degree disagrees with checkpoint.json");

  const fs::path state_path = dir / state_name;
  std::ifstream in(state_path, std::ios::binary);
  if (!in) fail_file(state_path, "cannot open");
  char magic[8];
  std::uint64_t floats = 0;
  if (!in.read(magic, 8) || std::memcmp(magic, kMagic, 8) != 0) fail_file(state_path, "not a training state file");
  if (!in.read(reinterpret_cast<char*>(&floats), 8)) fail_file(state_path, "truncated header");
  in.seekg(0, std::ios::end);
  const std::uint64_t size = std::uint64_t(in.tellg());
  if (size != 16 + floats * sizeof(float)) fail_file(state_path, "size does not match its header");
  c.state.resize(floats);
  in.seekg(16);
  if (floats && !in.read(reinterpret_cast<char*>(c.state.data()), std::streamsize(floats * sizeof(float))))
    fail_file(state_path, "truncated data");
  const std::size_t per = DeviceGaussians::kStateFloatsPerGaussian;
  if (floats != per * c.model.size())
    fail_file(state_path, "holds " + std::to_string(floats) + " floats, the model of " +
                              std::to_string(c.model.size()) + " Gaussians needs " + std::to_string(per * c.model.size()));
  return c;
}

}  // namespace splatpose::train
