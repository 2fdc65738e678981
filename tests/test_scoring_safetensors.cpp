// safetensors reader/writer: round trip, other float dtypes, and every malformation the
// reader must reject with "<path>: <problem>".
#include <gtest/gtest.h>

#include <algorithm>
#include <cstring>
#include <fstream>
#include <random>
#include <string>
#include <vector>

#include "engine/core/error.hpp"
#include "scoring/cnn/safetensors.hpp"
#include "testkit/testkit.hpp"

namespace fs = std::filesystem;
using namespace splatpose;
using namespace splatpose::scoring;

namespace {

std::vector<std::uint8_t> raw_file(const std::string& header, const std::vector<std::uint8_t>& data) {
  std::vector<std::uint8_t> out(8 + header.size() + data.size());
  const std::uint64_t n = header.size();
  std::memcpy(out.data(), &n, 8);
  std::copy(header.begin(), header.end(), out.begin() + 8);
  std::copy(data.begin(), data.end(), out.begin() + 8 + static_cast<std::ptrdiff_t>(header.size()));
  return out;
}

std::vector<std::uint8_t> floats(const std::vector<float>& v) {
  std::vector<std::uint8_t> b(4 * v.size());
  std::memcpy(b.data(), v.data(), b.size());
  return b;
}

fs::path write_raw(const fs::path& dir, const std::string& name, const std::vector<std::uint8_t>& bytes) {
  const fs::path p = dir / name;
  std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  return p;
}

// Expects read_safetensors(path) to throw Error("<path>: ...<needle>...").
void expect_rejected(const fs::path& path, const std::string& needle) {
  try {
    read_safetensors(path);
    ADD_FAILURE() << path << " was accepted";
  } catch (const Error& e) {
    const std::string what = e.what();
    EXPECT_EQ(what.rfind(path.string() + ": ", 0), 0u) << what;
    EXPECT_NE(what.find(needle), std::string::npos) << "message '" << what << "' lacks '" << needle << "'";
  }
}

}  // namespace

TEST(ScoringSafetensors, RoundTripKeepsTensorsAndMetadata) {
  const fs::path dir = testkit::temp_dir("safetensors_roundtrip");
  SafetensorsFile f;
  f.tensors["conv/kernel"] = {{2, 3}, {1.0f, -2.5f, 3.25f, 0.0f, 1e-30f, -7.0f}};
  f.tensors["scalar"] = {{}, {42.0f}};
  f.tensors["empty"] = {{0, 4}, {}};
  f.tensors["a_first"] = {{3}, {0.1f, 0.2f, 0.3f}};
  f.metadata["format"] = "test";
  f.metadata["json"] = R"({"nested": [1, 2]})";
  const fs::path path = dir / "sub" / "w.safetensors";
  write_safetensors(path, f);
  EXPECT_EQ(testkit::list_files(dir), std::vector<std::string>{"sub/w.safetensors"});  // no temporary left

  const SafetensorsFile g = read_safetensors(path);
  EXPECT_EQ(g.metadata, f.metadata);
  ASSERT_EQ(g.tensors.size(), f.tensors.size());
  for (const auto& [name, t] : f.tensors) {
    ASSERT_TRUE(g.contains(name)) << name;
    EXPECT_EQ(g.get(name).shape, t.shape) << name;
    EXPECT_EQ(g.get(name).values, t.values) << name;
  }
  EXPECT_EQ(g.source, path.string());

  // Header padded so tensor data starts 8-byte aligned.
  const auto bytes = serialize_safetensors(f);
  std::uint64_t header_len = 0;
  std::memcpy(&header_len, bytes.data(), 8);
  EXPECT_EQ(header_len % 8, 0u);
}

TEST(ScoringSafetensors, GetReportsMissingAndMisshapenTensors) {
  SafetensorsFile f;
  f.source = "w.safetensors";
  f.tensors["x"] = {{2}, {1.0f, 2.0f}};
  EXPECT_EQ(f.get("x", {2}).values.size(), 2u);
  EXPECT_THROW(
      {
        try {
          f.get("y");
        } catch (const Error& e) {
          EXPECT_STREQ(e.what(), "w.safetensors: tensor 'y' missing");
          throw;
        }
      },
      Error);
  EXPECT_THROW(
      {
        try {
          f.get("x", {1, 2});
        } catch (const Error& e) {
          EXPECT_STREQ(e.what(), "w.safetensors: tensor 'x' has shape [2], expected [1,2]");
          throw;
        }
      },
      Error);
}

TEST(ScoringSafetensors, WriterRejectsInconsistentTensor) {
  SafetensorsFile f;
  f.tensors["x"] = {{2, 2}, {1.0f}};
  EXPECT_THROW(serialize_safetensors(f), Error);
}

TEST(ScoringSafetensors, ReadsHalfBfloatAndDouble) {
  const fs::path dir = testkit::temp_dir("safetensors_dtypes");
  // F16: 1.0 = 0x3c00, -2.0 = 0xc000, 65504 = 0x7bff, smallest subnormal 0x0001 = 2^-24.
  // BF16: 1.5 = 0x3fc0.  F64: 0.1.
  std::vector<std::uint8_t> data = {0x00, 0x3c, 0x00, 0xc0, 0xff, 0x7b, 0x01, 0x00, 0xc0, 0x3f};
  const double d = 0.1;
  data.resize(16);  // pad so the F64 starts at 16
  std::vector<std::uint8_t> dbytes(8);
  std::memcpy(dbytes.data(), &d, 8);
  data.insert(data.end(), dbytes.begin(), dbytes.end());
  const std::string header =
      R"({"h":{"dtype":"F16","shape":[4],"data_offsets":[0,8]},"b":{"dtype":"BF16","shape":[1],"data_offsets":[8,10]},)"
      R"("d":{"dtype":"F64","shape":[1],"data_offsets":[16,24]}})";
  const auto f = read_safetensors(write_raw(dir, "t.safetensors", raw_file(header, data)));
  EXPECT_EQ(f.get("h").values, (std::vector<float>{1.0f, -2.0f, 65504.0f, 5.9604644775390625e-8f}));
  EXPECT_EQ(f.get("b").values, std::vector<float>{1.5f});
  EXPECT_EQ(f.get("d").values, std::vector<float>{0.1f});
}

TEST(ScoringSafetensors, RejectsMalformedFiles) {
  const fs::path dir = testkit::temp_dir("safetensors_malformed");
  const auto two = floats({1.0f, 2.0f});
  auto file = [&](const std::string& name, const std::string& header, const std::vector<std::uint8_t>& data) {
    return write_raw(dir, name, raw_file(header, data));
  };

  expect_rejected(dir / "missing.safetensors", "not found");
  expect_rejected(write_raw(dir, "short", {1, 2, 3}), "truncated");
  {
    auto b = raw_file(R"({"x":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})", two);
    const std::uint64_t huge = 1ull << 40;
    std::memcpy(b.data(), &huge, 8);
    expect_rejected(write_raw(dir, "len", b), "truncated");
  }
  expect_rejected(file("json", R"({"x":{"dtype":"F32",)", two), "not valid JSON");
  expect_rejected(file("array", "[1,2]", two), "not a JSON object");
  expect_rejected(file("nodtype", R"({"x":{"shape":[2],"data_offsets":[0,8]}})", two), "missing dtype");
  expect_rejected(file("noshape", R"({"x":{"dtype":"F32","data_offsets":[0,8]}})", two), "missing shape");
  expect_rejected(file("nooffsets", R"({"x":{"dtype":"F32","shape":[2]}})", two), "data_offsets");
  expect_rejected(file("dtype", R"({"x":{"dtype":"I64","shape":[1],"data_offsets":[0,8]}})", two), "unsupported dtype I64");
  expect_rejected(file("dtype2", R"({"x":{"dtype":"float","shape":[2],"data_offsets":[0,8]}})", two), "unsupported dtype");
  expect_rejected(file("range", R"({"x":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})", two), "out of range");
  expect_rejected(file("reversed", R"({"x":{"dtype":"F32","shape":[0],"data_offsets":[8,0]}})", two), "begin after end");
  expect_rejected(file("size", R"({"x":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}})", two), "needs 12");
  expect_rejected(file("negshape", R"({"x":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]}})", two), "non-negative");
  expect_rejected(file("overlap",
                       R"({"x":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"y":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}})",
                       two),
                  "overlap");
  expect_rejected(file("meta", R"({"__metadata__":{"k":1},"x":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}})", two),
                  "not a string");

  // A valid file cut short loses its last tensor's data.
  SafetensorsFile f;
  f.tensors["a"] = {{4}, {1, 2, 3, 4}};
  f.tensors["b"] = {{4}, {5, 6, 7, 8}};
  auto bytes = serialize_safetensors(f);
  bytes.resize(bytes.size() - 3);
  expect_rejected(write_raw(dir, "cut.safetensors", bytes), "out of range");
}

TEST(ScoringSafetensors, CorruptedBytesOnlyEverGiveError) {
  // Random byte changes and cuts of a valid file: parse succeeds or throws Error, nothing else.
  SafetensorsFile f;
  f.tensors["weight"] = {{2, 3}, {1, 2, 3, 4, 5, 6}};
  f.tensors["bias"] = {{3}, {7, 8, 9}};
  f.metadata["k"] = "v";
  const auto good = serialize_safetensors(f);
  std::mt19937 gen(1);
  const char alphabet[] = "{}[],:\"0123456789-eE.FBI6 ";
  for (int trial = 0; trial < 3000; ++trial) {
    auto bytes = good;
    const int edits = 1 + static_cast<int>(gen() % 3);
    for (int e = 0; e < edits; ++e) {
      const size_t pos = gen() % bytes.size();
      bytes[pos] = gen() % 2 ? static_cast<std::uint8_t>(alphabet[gen() % (sizeof alphabet - 1)]) : static_cast<std::uint8_t>(gen());
    }
    if (gen() % 4 == 0) bytes.resize(gen() % bytes.size());
    try {
      parse_safetensors(bytes, "fuzz");
    } catch (const Error& e) {
      EXPECT_EQ(std::string(e.what()).rfind("fuzz: ", 0), 0u) << e.what();
    } catch (const std::exception& e) {
      ADD_FAILURE() << "trial " << trial << ": non-Error exception " << e.what();
    }
  }
}
