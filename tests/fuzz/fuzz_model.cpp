// A model folder as detect reads it: model.json, then sparse/references.bin (the input is
// both, cut at "\n--8<--\n").
#include "cli/pipeline/model_dir.hpp"
#include "fuzz_input.hpp"
#include "sfm/index.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace splatpose;
  const auto [json, index] = fuzz::split_two({reinterpret_cast<const char*>(data), size});
  const auto dir = fuzz::scratch() / "model";
  std::filesystem::create_directories(pipeline::sparse_dir(dir));
  fuzz::write_bytes(pipeline::model_json_path(dir), json);
  fuzz::write_bytes(pipeline::sparse_dir(dir) / sfm::kIndexFile, index);
  fuzz::expect_error_or_success([&] { pipeline::read_model_info(dir); });
  fuzz::expect_error_or_success([&] { sfm::read_index(pipeline::sparse_dir(dir) / sfm::kIndexFile); });
  return 0;
}
