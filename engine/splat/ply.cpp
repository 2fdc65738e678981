#include "engine/splat/ply.hpp"

#include <algorithm>
#include <array>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <optional>
#include <sstream>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"

namespace splatpose::splat {
namespace fs = std::filesystem;

static_assert(std::endian::native == std::endian::little, "the .ply writer assumes a little-endian host");

namespace {

enum class Format { ascii, binary_le, binary_be };

enum class Type { i8, u8, i16, u16, i32, u32, f32, f64 };

std::optional<Type> parse_type(const std::string& s) {
  if (s == "char" || s == "int8") return Type::i8;
  if (s == "uchar" || s == "uint8") return Type::u8;
  if (s == "short" || s == "int16") return Type::i16;
  if (s == "ushort" || s == "uint16") return Type::u16;
  if (s == "int" || s == "int32") return Type::i32;
  if (s == "uint" || s == "uint32") return Type::u32;
  if (s == "float" || s == "float32") return Type::f32;
  if (s == "double" || s == "float64") return Type::f64;
  return std::nullopt;
}

std::size_t type_size(Type t) {
  switch (t) {
    case Type::i8: case Type::u8: return 1;
    case Type::i16: case Type::u16: return 2;
    case Type::i32: case Type::u32: case Type::f32: return 4;
    case Type::f64: return 8;
  }
  return 0;
}

// Where a vertex property's value goes: an array of the model and the index within the
// Gaussian's block, or nowhere.
enum class Target { none, position, log_scale, rotation, opacity, dc, rest };

struct Property {
  std::string name;
  std::string type_name;
  Type type = Type::f32;
  bool is_list = false;
  Type count_type = Type::u8;
  Target target = Target::none;
  int component = 0;
};

struct Element {
  std::string name;
  std::uint64_t count = 0;
  std::vector<Property> properties;
};

struct Header {
  Format format = Format::ascii;
  std::vector<Element> elements;
};

std::vector<std::string> split_words(const std::string& line) {
  std::vector<std::string> words;
  std::istringstream ss(line);
  for (std::string w; ss >> w;) words.push_back(w);
  return words;
}

Header read_header(std::istream& in, const fs::path& path) {
  // A binary file without "end_header" would otherwise be read whole as header text.
  constexpr std::size_t kMaxHeader = 1 << 20;
  std::size_t consumed = 0;
  auto bad_magic = [&] { fail_file(path, "not a PLY file (it does not start with \"ply\")"); };
  auto next_line = [&](std::string& line) {
    line.clear();
    for (int c; (c = in.get()) != std::char_traits<char>::eof();) {
      if (++consumed > kMaxHeader) fail_file(path, "PLY header has no end_header within 1 MiB");
      if (c == '\n') {
        if (!line.empty() && line.back() == '\r') line.pop_back();
        return true;
      }
      line.push_back(static_cast<char>(c));
      if (consumed < 5 && std::string_view("ply\r").substr(0, line.size()) != line) bad_magic();
    }
    return false;  // a header line always ends with a newline
  };
  std::string line;
  if (!next_line(line) || line != "ply") bad_magic();

  Header h;
  bool have_format = false;
  int line_no = 1;
  for (;;) {
    if (!next_line(line)) fail_file(path, "PLY header ends before end_header");
    ++line_no;
    const auto w = split_words(line);
    const std::string where = "PLY header line " + std::to_string(line_no) + ": ";
    if (w.empty() || w[0] == "comment" || w[0] == "obj_info") continue;
    if (w[0] == "end_header") break;
    if (w[0] == "format") {
      if (w.size() != 3) fail_file(path, where + "malformed format line");
      if (w[1] == "ascii") h.format = Format::ascii;
      else if (w[1] == "binary_little_endian") h.format = Format::binary_le;
      else if (w[1] == "binary_big_endian") h.format = Format::binary_be;
      else fail_file(path, where + "unknown format '" + w[1] + "'");
      if (w[2] != "1.0") fail_file(path, where + "unsupported PLY version '" + w[2] + "'");
      have_format = true;
    } else if (w[0] == "element") {
      if (w.size() != 3) fail_file(path, where + "malformed element line");
      Element e;
      e.name = w[1];
      const char* end = w[2].data() + w[2].size();
      auto [p, ec] = std::from_chars(w[2].data(), end, e.count);
      if (ec != std::errc() || p != end) fail_file(path, where + "element count '" + w[2] + "' is not a non-negative integer");
      h.elements.push_back(std::move(e));
    } else if (w[0] == "property") {
      if (h.elements.empty()) fail_file(path, where + "property before any element");
      Property prop;
      if (w.size() >= 2 && w[1] == "list") {
        if (w.size() != 5) fail_file(path, where + "malformed list property");
        const auto ct = parse_type(w[2]);
        const auto vt = parse_type(w[3]);
        if (!ct || !vt) fail_file(path, where + "unknown property type");
        if (*ct == Type::f32 || *ct == Type::f64) fail_file(path, where + "list count type must be an integer");
        prop.is_list = true;
        prop.count_type = *ct;
        prop.type = *vt;
        prop.type_name = "list";
        prop.name = w[4];
      } else {
        if (w.size() != 3) fail_file(path, where + "malformed property line");
        const auto t = parse_type(w[1]);
        if (!t) fail_file(path, where + "unknown property type '" + w[1] + "'");
        prop.type = *t;
        prop.type_name = w[1];
        prop.name = w[2];
      }
      for (const auto& other : h.elements.back().properties)
        if (other.name == prop.name) fail_file(path, where + "duplicate property '" + prop.name + "'");
      h.elements.back().properties.push_back(std::move(prop));
    } else {
      fail_file(path, where + "unexpected keyword '" + w[0] + "'");
    }
  }
  if (!have_format) fail_file(path, "PLY header has no format line");
  return h;
}

// Assigns targets to the vertex properties; returns the SH degree.
int bind_vertex_properties(Element& vertex, const fs::path& path) {
  struct Required {
    const char* name;
    Target target;
    int component;
  };
  static const Required required[] = {
      {"x", Target::position, 0},      {"y", Target::position, 1},      {"z", Target::position, 2},
      {"f_dc_0", Target::dc, 0},       {"f_dc_1", Target::dc, 1},       {"f_dc_2", Target::dc, 2},
      {"opacity", Target::opacity, 0}, {"scale_0", Target::log_scale, 0}, {"scale_1", Target::log_scale, 1},
      {"scale_2", Target::log_scale, 2}, {"rot_0", Target::rotation, 0}, {"rot_1", Target::rotation, 1},
      {"rot_2", Target::rotation, 2},  {"rot_3", Target::rotation, 3},
  };
  auto bind = [&](Property& p, Target t, int c) {
    if (p.is_list || p.type != Type::f32)
      fail_file(path, "vertex property '" + p.name + "' has type " + p.type_name + ", expected float");
    p.target = t;
    p.component = c;
  };
  for (const auto& r : required) {
    auto it = std::find_if(vertex.properties.begin(), vertex.properties.end(), [&](const Property& p) { return p.name == r.name; });
    if (it == vertex.properties.end()) fail_file(path, std::string("missing vertex property '") + r.name + "'");
    bind(*it, r.target, r.component);
  }
  // f_rest_i must be exactly 0..3K-1 for one of the SH degrees.
  std::vector<Property*> rest;
  for (auto& p : vertex.properties) {
    if (p.name.rfind("f_rest_", 0) != 0) continue;
    const std::string digits = p.name.substr(7);
    unsigned index = 0;
    auto [q, ec] = std::from_chars(digits.data(), digits.data() + digits.size(), index);
    if (digits.empty() || ec != std::errc() || q != digits.data() + digits.size() || index >= 45)
      fail_file(path, "unexpected vertex property '" + p.name + "'");
    if (rest.size() <= index) rest.resize(index + 1, nullptr);
    rest[index] = &p;
  }
  const std::size_t n_rest = rest.size();
  int degree = -1;
  for (int d = 0; d <= 3; ++d)
    if (n_rest == static_cast<std::size_t>(3 * sh_rest_per_channel(d))) degree = d;
  if (degree < 0) fail_file(path, "f_rest_ properties go up to f_rest_" + std::to_string(n_rest - 1) + "; expected 0, 9, 24 or 45 of them (SH degree 0..3)");
  const int k_per = sh_rest_per_channel(degree);
  for (std::size_t i = 0; i < n_rest; ++i) {
    if (!rest[i]) fail_file(path, "missing vertex property 'f_rest_" + std::to_string(i) + "'");
    // .ply channel-major index c*K + (k-1) -> storage c*15 + (k-1).
    const int c = static_cast<int>(i) / k_per, k = static_cast<int>(i) % k_per;
    bind(*rest[i], Target::rest, c * kShRestPerChannel + k);
  }
  return degree;
}

// Buffered binary reader over the rest of the stream.
class BinarySource {
 public:
  BinarySource(std::istream& in, bool swap) : in_(in), swap_(swap), buf_(1 << 20) {}
  // Copies n bytes (at most 8) into dst, byte-swapped for big-endian files; false at end of data.
  bool read(std::array<unsigned char, 8>& dst, std::size_t n) {
    n = std::min<std::size_t>(n, dst.size());
    if (end_ - pos_ < n && !refill(n)) return false;
    for (std::size_t i = 0; i < n; ++i) dst[i] = static_cast<unsigned char>(buf_[swap_ ? pos_ + n - 1 - i : pos_ + i]);
    pos_ += n;
    consumed_ += n;
    return true;
  }
  bool at_end() { return end_ == pos_ && !refill(1); }
  std::uint64_t consumed() const { return consumed_; }

 private:
  bool refill(std::size_t need) {
    std::memmove(buf_.data(), buf_.data() + pos_, end_ - pos_);
    end_ -= pos_;
    pos_ = 0;
    in_.read(buf_.data() + end_, static_cast<std::streamsize>(buf_.size() - end_));
    end_ += static_cast<std::size_t>(in_.gcount());
    return end_ >= need;
  }
  std::istream& in_;
  bool swap_;
  std::vector<char> buf_;
  std::size_t pos_ = 0, end_ = 0;
  std::uint64_t consumed_ = 0;
};

// Whitespace-separated tokens of the ascii body.
class AsciiSource {
 public:
  explicit AsciiSource(std::istream& in) {
    std::ostringstream ss;
    ss << in.rdbuf();
    text_ = ss.str();
  }
  std::size_t size() const { return text_.size(); }
  // Next token as a float or double (bit-exact with from_chars); nullopt at end of data,
  // throws via `bad` on a non-number.
  template <typename T>
  std::optional<T> next(const std::function<void()>& bad) {
    skip_space();
    if (pos_ >= text_.size()) return std::nullopt;
    const char* b = text_.data() + pos_;
    const char* e = text_.data() + text_.size();
    const char* t = b;
    while (t < e && !is_space(*t)) ++t;
    T v{};
    auto [p, ec] = std::from_chars(b, t, v);
    if (p != t || (ec != std::errc() && ec != std::errc::result_out_of_range)) bad();
    if (ec == std::errc::result_out_of_range) {
      // from_chars leaves v untouched for denormals and overflow; strtod rounds them
      // (to the denormal, or to inf, which the caller rejects).
      const std::string token(b, t);
      v = std::is_same_v<T, float> ? static_cast<T>(std::strtof(token.c_str(), nullptr)) : static_cast<T>(std::strtod(token.c_str(), nullptr));
    }
    pos_ = static_cast<std::size_t>(t - text_.data());
    return v;
  }
  bool at_end() {
    skip_space();
    return pos_ >= text_.size();
  }

 private:
  static bool is_space(char c) { return c == ' ' || c == '\t' || c == '\n' || c == '\r' || c == '\f' || c == '\v'; }
  void skip_space() {
    while (pos_ < text_.size() && is_space(text_[pos_])) ++pos_;
  }
  std::string text_;
  std::size_t pos_ = 0;
};

double decode(Type t, const unsigned char* b) {
  switch (t) {
    case Type::i8: { std::int8_t v; std::memcpy(&v, b, 1); return v; }
    case Type::u8: return b[0];
    case Type::i16: { std::int16_t v; std::memcpy(&v, b, 2); return v; }
    case Type::u16: { std::uint16_t v; std::memcpy(&v, b, 2); return v; }
    case Type::i32: { std::int32_t v; std::memcpy(&v, b, 4); return v; }
    case Type::u32: { std::uint32_t v; std::memcpy(&v, b, 4); return v; }
    case Type::f32: { float v; std::memcpy(&v, b, 4); return v; }
    case Type::f64: { double v; std::memcpy(&v, b, 8); return v; }
  }
  return 0;
}

std::string describe_row(const Element& e, std::uint64_t row) {
  return e.name + " " + std::to_string(row) + " of " + std::to_string(e.count);
}

}  // namespace

GaussianModel read_ply(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) fail_file(path, "file not found");
  if (fs::is_directory(path, ec)) fail_file(path, "is a directory, expected a .ply file");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail_file(path, "cannot open for reading");

  Header h = read_header(in, path);
  std::size_t vertex_index = h.elements.size();
  for (std::size_t i = 0; i < h.elements.size(); ++i) {
    if (h.elements[i].name != "vertex") continue;
    if (vertex_index != h.elements.size()) fail_file(path, "more than one vertex element");
    vertex_index = i;
  }
  if (vertex_index == h.elements.size()) fail_file(path, "no vertex element");
  Element& vertex = h.elements[vertex_index];

  GaussianModel m;
  m.sh_degree = bind_vertex_properties(vertex, path);

  // Cheap plausibility check before allocating: every property takes at least one byte
  // (binary) or two characters (ascii).
  const auto data_start = in.tellg();
  in.seekg(0, std::ios::end);
  const auto file_end = in.tellg();
  in.seekg(data_start);
  const std::uint64_t data_bytes = static_cast<std::uint64_t>(file_end - data_start);
  std::uint64_t min_vertex_bytes = 0;
  for (const auto& p : vertex.properties)
    min_vertex_bytes += h.format == Format::ascii ? 2 : (p.is_list ? type_size(p.count_type) : type_size(p.type));
  if (vertex.count > data_bytes / std::max<std::uint64_t>(min_vertex_bytes, 1))
    fail_file(path, "truncated: the header declares " + std::to_string(vertex.count) + " vertices but only " +
                        std::to_string(data_bytes) + " bytes of data follow");
  m.resize(static_cast<std::size_t>(vertex.count));

  auto store = [&](const Property& p, std::uint64_t row, float v) {
    if (p.target == Target::none) return;
    if (!std::isfinite(v))
      fail_file(path, "vertex " + std::to_string(row) + ": property '" + p.name + "' is " + (std::isnan(v) ? "NaN" : "infinite"));
    const std::size_t g = static_cast<std::size_t>(row);
    switch (p.target) {
      case Target::position: m.positions[3 * g + p.component] = v; break;
      case Target::log_scale: m.log_scales[3 * g + p.component] = v; break;
      case Target::rotation: m.rotations[4 * g + p.component] = v; break;
      case Target::opacity: m.opacity_logits[g] = v; break;
      case Target::dc: m.sh_dc[3 * g + p.component] = v; break;
      case Target::rest: m.sh_rest[g * kShRestPerGaussian + p.component] = v; break;
      case Target::none: break;
    }
  };

  if (h.format == Format::ascii) {
    AsciiSource src(in);
    for (const auto& e : h.elements) {
      for (std::uint64_t row = 0; row < e.count; ++row) {
        for (const auto& p : e.properties) {
          auto bad = [&] { fail_file(path, describe_row(e, row) + ": property '" + p.name + "' is not a number"); };
          auto truncated = [&] { fail_file(path, "truncated: data ends in " + describe_row(e, row)); };
          std::uint64_t items = 1;
          if (p.is_list) {
            const auto n = src.next<double>(bad);
            if (!n) truncated();
            if (*n < 0 || *n != std::floor(*n)) bad();
            items = static_cast<std::uint64_t>(*n);
          }
          for (std::uint64_t i = 0; i < items; ++i) {
            if (p.target != Target::none) {
              const auto v = src.next<float>(bad);
              if (!v) truncated();
              store(p, row, *v);
            } else if (!src.next<double>(bad)) {
              truncated();
            }
          }
        }
      }
    }
    if (!src.at_end()) fail_file(path, "vertex count mismatch: data continues after the declared elements");
  } else {
    BinarySource src(in, h.format == Format::binary_be);
    std::array<unsigned char, 8> b{};
    for (const auto& e : h.elements) {
      for (std::uint64_t row = 0; row < e.count; ++row) {
        for (const auto& p : e.properties) {
          auto truncated = [&] { fail_file(path, "truncated: data ends in " + describe_row(e, row)); };
          std::uint64_t items = 1;
          if (p.is_list) {
            if (!src.read(b, type_size(p.count_type))) truncated();
            const double n = decode(p.count_type, b.data());
            if (n < 0) fail_file(path, describe_row(e, row) + ": negative list length in '" + p.name + "'");
            items = static_cast<std::uint64_t>(n);
          }
          const std::size_t sz = type_size(p.type);
          for (std::uint64_t i = 0; i < items; ++i) {
            if (!src.read(b, sz)) truncated();
            if (p.target != Target::none) {
              float v;
              std::memcpy(&v, b.data(), 4);
              store(p, row, v);
            }
          }
        }
      }
    }
    if (!src.at_end())
      fail_file(path, "vertex count mismatch: " + std::to_string(data_bytes - src.consumed()) +
                          " bytes of data follow the declared elements");
  }

  try {
    m.validate();
  } catch (const Error& err) {
    fail_file(path, err.what());
  }
  return m;
}

void write_ply(const fs::path& path, const GaussianModel& model) {
  try {
    model.validate();
  } catch (const Error& err) {
    fail_file(path, err.what());
  }
  const int k_per = sh_rest_per_channel(model.sh_degree);
  const int n_rest = 3 * k_per;

  std::string header = "ply\nformat binary_little_endian 1.0\nelement vertex " + std::to_string(model.size()) + "\n";
  for (const char* name : {"x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"})
    header += std::string("property float ") + name + "\n";
  for (int i = 0; i < n_rest; ++i) header += "property float f_rest_" + std::to_string(i) + "\n";
  for (const char* name : {"opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"})
    header += std::string("property float ") + name + "\n";
  header += "end_header\n";

  const std::size_t floats_per_row = 3 + 3 + 3 + static_cast<std::size_t>(n_rest) + 1 + 3 + 4;
  write_atomically(path, [&](const fs::path& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) fail_file(tmp, "cannot open for writing");
    out.write(header.data(), static_cast<std::streamsize>(header.size()));
    constexpr std::size_t kChunk = 1 << 14;  // rows per write
    std::vector<float> rows;
    rows.reserve(kChunk * floats_per_row);
    for (std::size_t g0 = 0; g0 < model.size(); g0 += kChunk) {
      rows.clear();
      const std::size_t g1 = std::min(model.size(), g0 + kChunk);
      for (std::size_t g = g0; g < g1; ++g) {
        rows.insert(rows.end(), &model.positions[3 * g], &model.positions[3 * g] + 3);
        rows.insert(rows.end(), {0.0f, 0.0f, 0.0f});
        rows.insert(rows.end(), &model.sh_dc[3 * g], &model.sh_dc[3 * g] + 3);
        for (int c = 0; c < 3; ++c)
          for (int k = 1; k <= k_per; ++k) rows.push_back(model.rest(g, c, k));
        rows.push_back(model.opacity_logits[g]);
        rows.insert(rows.end(), &model.log_scales[3 * g], &model.log_scales[3 * g] + 3);
        rows.insert(rows.end(), &model.rotations[4 * g], &model.rotations[4 * g] + 4);
      }
      out.write(reinterpret_cast<const char*>(rows.data()), static_cast<std::streamsize>(rows.size() * sizeof(float)));
    }
    out.close();
    if (!out) fail_file(path, "write failed");
  });
}

}  // namespace splatpose::splat
