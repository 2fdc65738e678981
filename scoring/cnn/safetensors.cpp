#include "scoring/cnn/safetensors.hpp"

#include <algorithm>
#include <bit>
#include <cstring>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"

namespace splatpose::scoring {
namespace fs = std::filesystem;
using nlohmann::json;

static_assert(std::endian::native == std::endian::little, "safetensors I/O assumes a little-endian host");

std::int64_t NamedTensor::numel() const {
  std::int64_t n = 1;
  for (auto d : shape) n *= d;
  return n;
}

static std::string shape_text(const std::vector<std::int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i) s += ',';
    s += std::to_string(shape[i]);
  }
  return s + "]";
}

const NamedTensor& SafetensorsFile::get(const std::string& name) const {
  auto it = tensors.find(name);
  if (it == tensors.end()) throw Error((source.empty() ? "weights" : source) + ": tensor '" + name + "' missing");
  return it->second;
}

const NamedTensor& SafetensorsFile::get(const std::string& name, const std::vector<std::int64_t>& shape) const {
  const NamedTensor& t = get(name);
  if (t.shape != shape)
    throw Error((source.empty() ? "weights" : source) + ": tensor '" + name + "' has shape " + shape_text(t.shape) +
                ", expected " + shape_text(shape));
  return t;
}

namespace {

float half_to_float(std::uint16_t h) {
  const std::uint32_t sign = static_cast<std::uint32_t>(h & 0x8000u) << 16;
  const std::uint32_t exp = (h >> 10) & 0x1fu;
  std::uint32_t mant = h & 0x3ffu;
  if (exp == 0) {
    // Subnormal halves are exact in float: mant * 2^-24.
    float v = static_cast<float>(mant) * 5.9604644775390625e-8f;
    return sign ? -v : v;
  }
  const std::uint32_t bits = exp == 31 ? sign | 0x7f800000u | (mant << 13) : sign | ((exp + 112) << 23) | (mant << 13);
  return std::bit_cast<float>(bits);
}

float bf16_to_float(std::uint16_t b) { return std::bit_cast<float>(static_cast<std::uint32_t>(b) << 16); }

template <typename T>
T load(const std::uint8_t* p) {
  T v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

int dtype_size(const std::string& dtype) {
  if (dtype == "F32") return 4;
  if (dtype == "F16" || dtype == "BF16") return 2;
  if (dtype == "F64") return 8;
  return 0;
}

}  // namespace

SafetensorsFile parse_safetensors(const std::vector<std::uint8_t>& bytes, const std::string& name) {
  auto bad = [&](const std::string& problem) -> void { throw Error(name + ": " + problem); };
  if (bytes.size() < 8) bad("truncated: " + std::to_string(bytes.size()) + " bytes, no safetensors header");
  const auto header_len = load<std::uint64_t>(bytes.data());
  if (header_len > bytes.size() - 8)
    bad("truncated: header claims " + std::to_string(header_len) + " bytes, file has " + std::to_string(bytes.size() - 8) +
        " after the length");
  const std::uint8_t* data = bytes.data() + 8 + header_len;
  const std::uint64_t data_size = bytes.size() - 8 - header_len;

  json header;
  try {
    header = json::parse(bytes.begin() + 8, bytes.begin() + 8 + static_cast<std::ptrdiff_t>(header_len));
  } catch (const json::exception& e) {
    bad(std::string("header is not valid JSON (") + e.what() + ")");
  }
  if (!header.is_object()) bad("header is not a JSON object");

  SafetensorsFile file;
  file.source = name;
  struct Span {
    std::uint64_t begin, end;
    std::string name;
  };
  std::vector<Span> spans;
  for (auto& [key, entry] : header.items()) {
    if (key == "__metadata__") {
      if (!entry.is_object()) bad("__metadata__ is not an object");
      for (auto& [mk, mv] : entry.items()) {
        if (!mv.is_string()) bad("__metadata__ value '" + mk + "' is not a string");
        file.metadata[mk] = mv.get<std::string>();
      }
      continue;
    }
    const std::string where = "tensor '" + key + "': ";
    if (!entry.is_object()) bad(where + "entry is not an object");
    if (!entry.contains("dtype") || !entry["dtype"].is_string()) bad(where + "missing dtype");
    if (!entry.contains("shape") || !entry["shape"].is_array()) bad(where + "missing shape");
    if (!entry.contains("data_offsets") || !entry["data_offsets"].is_array() || entry["data_offsets"].size() != 2)
      bad(where + "missing data_offsets [begin, end]");
    const std::string dtype = entry["dtype"].get<std::string>();
    const int esize = dtype_size(dtype);
    if (esize == 0) bad(where + "unsupported dtype " + dtype + " (expected F32, F16, BF16 or F64)");

    NamedTensor t;
    std::uint64_t count = 1;
    for (const auto& d : entry["shape"]) {
      if (!d.is_number_unsigned()) bad(where + "shape entries must be non-negative integers");
      const auto v = d.get<std::uint64_t>();
      if (v != 0 && count > std::numeric_limits<std::uint32_t>::max() / v) bad(where + "shape too large");
      count *= v;
      t.shape.push_back(static_cast<std::int64_t>(v));
    }
    const auto& off = entry["data_offsets"];
    if (!off[0].is_number_unsigned() || !off[1].is_number_unsigned())
      bad(where + "data_offsets must be non-negative integers");
    const auto begin = off[0].get<std::uint64_t>(), end = off[1].get<std::uint64_t>();
    if (begin > end) bad(where + "data_offsets begin after end");
    if (end > data_size)
      bad(where + "data_offsets [" + std::to_string(begin) + ", " + std::to_string(end) + ") out of range (data is " +
          std::to_string(data_size) + " bytes; truncated file?)");
    if (end - begin != count * esize)
      bad(where + "data_offsets cover " + std::to_string(end - begin) + " bytes, shape " + shape_text(t.shape) + " of " +
          dtype + " needs " + std::to_string(count * esize));
    spans.push_back({begin, end, key});

    t.values.resize(count);
    const std::uint8_t* p = data + begin;
    for (std::uint64_t i = 0; i < count; ++i) {
      if (dtype == "F32") t.values[i] = load<float>(p + 4 * i);
      else if (dtype == "F16") t.values[i] = half_to_float(load<std::uint16_t>(p + 2 * i));
      else if (dtype == "BF16") t.values[i] = bf16_to_float(load<std::uint16_t>(p + 2 * i));
      else t.values[i] = static_cast<float>(load<double>(p + 8 * i));
    }
    file.tensors.emplace(key, std::move(t));
  }
  std::sort(spans.begin(), spans.end(), [](const Span& a, const Span& b) { return a.begin < b.begin; });
  for (size_t i = 1; i < spans.size(); ++i)
    if (spans[i].begin < spans[i - 1].end)
      bad("tensors '" + spans[i - 1].name + "' and '" + spans[i].name + "' overlap");
  return file;
}

SafetensorsFile read_safetensors(const fs::path& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) fail_file(path, "file not found");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail_file(path, "cannot open for reading");
  std::vector<std::uint8_t> bytes(fs::file_size(path, ec));
  if (ec) fail_file(path, "cannot read size: " + ec.message());
  in.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  if (!in) fail_file(path, "read failed");
  return parse_safetensors(bytes, path.string());
}

std::vector<std::uint8_t> serialize_safetensors(const SafetensorsFile& file) {
  json header = json::object();
  if (!file.metadata.empty()) header["__metadata__"] = file.metadata;
  std::uint64_t offset = 0;
  for (const auto& [name, t] : file.tensors) {  // std::map: name order
    if (name == "__metadata__") throw Error("safetensors: '__metadata__' cannot name a tensor");
    if (static_cast<std::int64_t>(t.values.size()) != t.numel())
      throw Error("safetensors: tensor '" + name + "' holds " + std::to_string(t.values.size()) + " values, shape " +
                  shape_text(t.shape) + " needs " + std::to_string(t.numel()));
    const std::uint64_t n = 4 * t.values.size();
    header[name] = {{"dtype", "F32"}, {"shape", t.shape}, {"data_offsets", {offset, offset + n}}};
    offset += n;
  }
  std::string text;
  try {
    text = header.dump();
  } catch (const json::exception& e) {  // invalid UTF-8 in a name or metadata value
    throw Error(std::string("safetensors: cannot encode header (") + e.what() + ")");
  }
  text.append((8 - text.size() % 8) % 8, ' ');  // spec allows trailing spaces; keeps data aligned
  std::vector<std::uint8_t> out(8 + text.size() + offset);
  const std::uint64_t len = text.size();
  std::memcpy(out.data(), &len, 8);
  std::memcpy(out.data() + 8, text.data(), text.size());
  std::uint8_t* p = out.data() + 8 + text.size();
  for (const auto& [name, t] : file.tensors) {
    if (t.values.empty()) continue;  // data() may be null; memcpy must not see it
    std::memcpy(p, t.values.data(), 4 * t.values.size());
    p += 4 * t.values.size();
  }
  return out;
}

void write_safetensors(const fs::path& path, const SafetensorsFile& file) {
  const auto bytes = serialize_safetensors(file);
  write_file_atomically(path, bytes);
}

}  // namespace splatpose::scoring
