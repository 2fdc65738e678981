#pragma once
// safetensors (https://github.com/huggingface/safetensors) as the scorer needs it: an
// 8-byte little-endian header length, a JSON header mapping tensor names to
// {dtype, shape, data_offsets} plus an optional "__metadata__" string map, then the data.
// Everything is held as float32 in memory; F32, F16, BF16 and F64 files are read,
// F32 files are written.
#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace splatpose::scoring {

struct NamedTensor {
  std::vector<std::int64_t> shape;  // row-major, as stored
  std::vector<float> values;        // product(shape) values

  std::int64_t numel() const;
};

struct SafetensorsFile {
  std::map<std::string, NamedTensor> tensors;
  std::map<std::string, std::string> metadata;

  // Throws Error("<source>: tensor '<name>' missing") / wrong shape, so that loaders
  // report which file lacks what.
  const NamedTensor& get(const std::string& name) const;
  const NamedTensor& get(const std::string& name, const std::vector<std::int64_t>& shape) const;
  bool contains(const std::string& name) const { return tensors.count(name) != 0; }

  std::string source;  // path it was read from, for messages; empty when built in memory
};

// Reads and validates the whole file. Any malformation (truncated, header length beyond
// the file, bad JSON, missing fields, unknown dtype, offsets out of range or overlapping,
// byte count not matching the shape) throws Error("<path>: <problem>").
SafetensorsFile read_safetensors(const std::filesystem::path& path);

// Parses an in-memory image of a file; `name` is used in error messages.
SafetensorsFile parse_safetensors(const std::vector<std::uint8_t>& bytes, const std::string& name);

// Serialises as F32 with the header padded to 8 bytes, tensors in name order.
std::vector<std::uint8_t> serialize_safetensors(const SafetensorsFile& file);

// serialize_safetensors written atomically (never a half-written file under `path`).
void write_safetensors(const std::filesystem::path& path, const SafetensorsFile& file);

}  // namespace splatpose::scoring
