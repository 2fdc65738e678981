// Standard 3DGS .ply: bit-exact round trip for SH degrees 0..3, the exact header other
// tools expect, files from other tools (ascii, fewer f_rest, no normals, extra properties
// in any order, other elements, big endian), and every malformation giving one line
// "<path>: <problem>".
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "engine/core/error.hpp"
#include "engine/splat/ply.hpp"
#include "testkit/testkit.hpp"

namespace fs = std::filesystem;
using namespace splatpose;
using namespace splatpose::splat;

namespace {

struct Prop {
  std::string type, name;
};

// The properties of the standard layout for an SH degree, optionally without normals.
std::vector<Prop> standard_props(int degree, bool normals = true) {
  std::vector<Prop> p = {{"float", "x"}, {"float", "y"}, {"float", "z"}};
  if (normals) p.insert(p.end(), {{"float", "nx"}, {"float", "ny"}, {"float", "nz"}});
  for (int i = 0; i < 3; ++i) p.push_back({"float", "f_dc_" + std::to_string(i)});
  for (int i = 0; i < 3 * sh_rest_per_channel(degree); ++i) p.push_back({"float", "f_rest_" + std::to_string(i)});
  p.push_back({"float", "opacity"});
  for (int i = 0; i < 3; ++i) p.push_back({"float", "scale_" + std::to_string(i)});
  for (int i = 0; i < 4; ++i) p.push_back({"float", "rot_" + std::to_string(i)});
  return p;
}

void put(std::string& out, const std::string& type, double v, bool big_endian) {
  unsigned char b[8];
  std::size_t n = 0;
  auto raw = [&](const auto& x) {
    n = sizeof(x);
    std::memcpy(b, &x, n);
  };
  if (type == "float") raw(static_cast<float>(v));
  else if (type == "double") raw(v);
  else if (type == "uchar") raw(static_cast<std::uint8_t>(v));
  else if (type == "short") raw(static_cast<std::int16_t>(v));
  else if (type == "int") raw(static_cast<std::int32_t>(v));
  else if (type == "uint") raw(static_cast<std::uint32_t>(v));
  else ADD_FAILURE() << "test helper: type " << type;
  for (std::size_t i = 0; i < n; ++i) out.push_back(static_cast<char>(b[big_endian ? n - 1 - i : i]));
}

// A whole .ply in the given format; `declared` overrides the vertex count in the header.
std::string make_ply(const std::string& format, const std::vector<Prop>& props, const std::vector<std::vector<double>>& rows,
                     long declared = -1, const std::string& extra_header = "") {
  std::ostringstream h;
  h << "ply\nformat " << format << " 1.0\ncomment made by the test\nelement vertex "
    << (declared >= 0 ? static_cast<std::size_t>(declared) : rows.size()) << "\n";
  for (const auto& p : props) h << "property " << p.type << " " << p.name << "\n";
  h << extra_header << "end_header\n";
  std::string out = h.str();
  for (const auto& row : rows) {
    EXPECT_EQ(row.size(), props.size());
    if (format == "ascii") {
      std::ostringstream line;
      line.precision(9);
      for (std::size_t i = 0; i < row.size(); ++i) line << (i ? " " : "") << row[i];
      out += line.str() + "\n";
    } else {
      for (std::size_t i = 0; i < row.size(); ++i) put(out, props[i].type, row[i], format == "binary_big_endian");
    }
  }
  return out;
}

// Row values for the standard props: Gaussian g gets distinguishable values.
std::vector<double> standard_row(const std::vector<Prop>& props, int g) {
  std::vector<double> row;
  for (std::size_t i = 0; i < props.size(); ++i) row.push_back(props[i].name == "rot_0" ? 1.0 + g : 0.25 * g + 0.125 * static_cast<double>(i));
  return row;
}

fs::path write_bytes(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  return path;
}

void expect_bits_equal(const std::vector<float>& a, const std::vector<float>& b, const char* what) {
  ASSERT_EQ(a.size(), b.size()) << what;
  for (std::size_t i = 0; i < a.size(); ++i)
    ASSERT_EQ(std::bit_cast<std::uint32_t>(a[i]), std::bit_cast<std::uint32_t>(b[i])) << what << "[" << i << "]";
}

void expect_models_identical(const GaussianModel& a, const GaussianModel& b) {
  EXPECT_EQ(a.sh_degree, b.sh_degree);
  expect_bits_equal(a.positions, b.positions, "positions");
  expect_bits_equal(a.log_scales, b.log_scales, "log_scales");
  expect_bits_equal(a.rotations, b.rotations, "rotations");
  expect_bits_equal(a.opacity_logits, b.opacity_logits, "opacity_logits");
  expect_bits_equal(a.sh_dc, b.sh_dc, "sh_dc");
  expect_bits_equal(a.sh_rest, b.sh_rest, "sh_rest");
}

// The read must fail with exactly one line that starts with the path.
void expect_file_error(const fs::path& path, const std::string& fragment) {
  try {
    read_ply(path);
    ADD_FAILURE() << path << ": read succeeded, expected an error containing '" << fragment << "'";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_EQ(msg.rfind(path.string() + ": ", 0), 0u) << msg;
    EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
    EXPECT_NE(msg.find(fragment), std::string::npos) << msg;
  }
}

}  // namespace

TEST(SplatPly, RoundTripIsBitExactForEverySHDegree) {
  const fs::path dir = testkit::temp_dir("ply");
  for (int degree = 0; degree <= 3; ++degree) {
    RandomSceneOptions o;
    o.flat_fraction = 0.2;
    o.small_fraction = 0.2;
    o.behind_fraction = 0.1;
    GaussianModel m = random_scene(100 + degree, 300, degree, o);
    // Values that a text detour or a double conversion would not keep.
    m.positions[0] = std::numeric_limits<float>::denorm_min();
    m.positions[1] = -0.0f;
    m.positions[2] = std::numeric_limits<float>::max();
    m.sh_dc[0] = std::nextafter(1.0f, 2.0f);
    const fs::path path = dir / ("degree" + std::to_string(degree) + ".ply");
    write_ply(path, m);
    const GaussianModel back = read_ply(path);
    expect_models_identical(m, back);
    const std::size_t n_props = 3 + 3 + 3 + 3 * sh_rest_per_channel(degree) + 1 + 3 + 4;
    const std::string header = make_ply("binary_little_endian", standard_props(degree), {}, static_cast<long>(m.size()));
    EXPECT_EQ(fs::file_size(path), header.size() - std::string("comment made by the test\n").size() + m.size() * n_props * 4);
  }
}

TEST(SplatPly, HeaderIsTheOneThe3DGSCodeWrites) {
  const fs::path path = testkit::temp_dir("ply") / "model.ply";
  write_ply(path, random_scene(1, 5, 3));
  std::ifstream in(path, std::ios::binary);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::string expected = "ply\nformat binary_little_endian 1.0\nelement vertex 5\n";
  for (const auto& p : standard_props(3)) expected += "property float " + p.name + "\n";
  expected += "end_header\n";
  EXPECT_EQ(text.substr(0, expected.size()), expected);
  EXPECT_EQ(text.size(), expected.size() + 5 * 62 * 4);
  // Normals are written as zeros.
  float normals[3];
  std::memcpy(normals, text.data() + expected.size() + 12, 12);
  EXPECT_EQ(normals[0], 0.0f);
  EXPECT_EQ(normals[2], 0.0f);
}

TEST(SplatPly, EmptyModelRoundTrips) {
  const fs::path path = testkit::temp_dir("ply") / "empty.ply";
  GaussianModel m;
  m.sh_degree = 2;
  write_ply(path, m);
  const GaussianModel back = read_ply(path);
  EXPECT_EQ(back.size(), 0u);
  EXPECT_EQ(back.sh_degree, 2);
}

TEST(SplatPly, RestCoefficientsAreChannelMajor) {
  // Degree 1: f_rest_0..8 = (r k1 k2 k3, g k1 k2 k3, b k1 k2 k3).
  auto props = standard_props(1);
  std::vector<double> row(props.size(), 0.0);
  for (std::size_t i = 0; i < props.size(); ++i)
    if (props[i].name.rfind("f_rest_", 0) == 0) row[i] = 100 + std::stoi(props[i].name.substr(7));
    else if (props[i].name == "rot_0") row[i] = 1;
  const fs::path path = write_bytes(testkit::temp_dir("ply") / "d1.ply", make_ply("binary_little_endian", props, {row}));
  const GaussianModel m = read_ply(path);
  EXPECT_EQ(m.sh_degree, 1);
  for (int c = 0; c < 3; ++c)
    for (int k = 1; k <= 3; ++k) EXPECT_EQ(m.rest(0, c, k), 100 + c * 3 + (k - 1)) << c << " " << k;
  for (int k = 4; k <= 15; ++k) EXPECT_EQ(m.rest(0, 0, k), 0.0f);
}

TEST(SplatPly, ReadsHandWrittenAscii) {
  // Degree 0, no normals, properties shuffled, an extra integer property, CRLF lines.
  const std::string text =
      "ply\r\n"
      "format ascii 1.0\r\n"
      "comment hand written\r\n"
      "element vertex 2\r\n"
      "property float rot_0\r\nproperty float rot_1\r\nproperty float rot_2\r\nproperty float rot_3\r\n"
      "property uchar red\r\n"
      "property float opacity\r\n"
      "property float x\r\nproperty float y\r\nproperty float z\r\n"
      "property float scale_0\r\nproperty float scale_1\r\nproperty float scale_2\r\n"
      "property float f_dc_0\r\nproperty float f_dc_1\r\nproperty float f_dc_2\r\n"
      "end_header\r\n"
      "1 0 0 0 255 -1.5 0.1 0.2 0.3 -3 -3.5 -4 0.5 0.25 -0.125\r\n"
      "0.5 0.5 0.5 0.5 7 2 -1e-3 1e2 3.0e+1 0 0 0 1 2 3\r\n";
  const fs::path path = write_bytes(testkit::temp_dir("ply") / "ascii.ply", text);
  const GaussianModel m = read_ply(path);
  ASSERT_EQ(m.size(), 2u);
  EXPECT_EQ(m.sh_degree, 0);
  EXPECT_EQ(m.positions, (std::vector<float>{0.1f, 0.2f, 0.3f, -1e-3f, 100.0f, 30.0f}));
  EXPECT_EQ(m.log_scales, (std::vector<float>{-3.0f, -3.5f, -4.0f, 0, 0, 0}));
  EXPECT_EQ(m.rotations, (std::vector<float>{1, 0, 0, 0, 0.5f, 0.5f, 0.5f, 0.5f}));
  EXPECT_EQ(m.opacity_logits, (std::vector<float>{-1.5f, 2.0f}));
  EXPECT_EQ(m.sh_dc, (std::vector<float>{0.5f, 0.25f, -0.125f, 1, 2, 3}));
  EXPECT_EQ(m.sh_rest, std::vector<float>(90, 0.0f));
}

TEST(SplatPly, AsciiRoundTripOfWrittenValues) {
  // %.9g text is exact for floats: the ascii reader must be bit-exact too.
  const GaussianModel m = random_scene(7, 20, 2);
  auto props = standard_props(2);
  std::vector<std::vector<double>> rows;
  const int kp = sh_rest_per_channel(2);
  for (std::size_t g = 0; g < m.size(); ++g) {
    std::vector<double> r = {m.positions[3 * g], m.positions[3 * g + 1], m.positions[3 * g + 2], 0, 0, 0,
                             m.sh_dc[3 * g], m.sh_dc[3 * g + 1], m.sh_dc[3 * g + 2]};
    for (int c = 0; c < 3; ++c)
      for (int k = 1; k <= kp; ++k) r.push_back(m.rest(g, c, k));
    r.push_back(m.opacity_logits[g]);
    for (int a = 0; a < 3; ++a) r.push_back(m.log_scales[3 * g + a]);
    for (int a = 0; a < 4; ++a) r.push_back(m.rotations[4 * g + a]);
    rows.push_back(r);
  }
  const fs::path path = write_bytes(testkit::temp_dir("ply") / "a.ply", make_ply("ascii", props, rows));
  expect_models_identical(m, read_ply(path));
}

TEST(SplatPly, ReadsOtherToolsLayouts) {
  const fs::path dir = testkit::temp_dir("ply");
  // Degree 2 without normals, extra properties of other types scattered in, a second
  // element with a list property before the vertices, big and little endian.
  auto base = standard_props(2, false);
  std::vector<Prop> props;
  for (std::size_t i = 0; i < base.size(); ++i) {
    props.push_back(base[base.size() - 1 - i]);  // reversed order
    if (i == 3) props.push_back({"double", "filter_3D"});
    if (i == 10) props.push_back({"uchar", "red"});
    if (i == 20) props.push_back({"short", "label"});
  }
  std::vector<std::vector<double>> rows;
  for (int g = 0; g < 3; ++g) rows.push_back(standard_row(props, g));

  for (const std::string format : {"binary_little_endian", "binary_big_endian"}) {
    // "element camera 1 / property list uchar int ids" precedes the vertices.
    std::string file = "ply\nformat " + format + " 1.0\nelement camera 1\nproperty list uchar int ids\nproperty float f\n";
    std::string vertices = make_ply(format, props, rows);
    const std::size_t vstart = vertices.find("element vertex");
    file += vertices.substr(vstart);
    // Insert the camera element's data right after end_header.
    const std::size_t body = file.find("end_header\n") + 11;
    std::string cam;
    put(cam, "uchar", 2, format == "binary_big_endian");
    put(cam, "int", 7, format == "binary_big_endian");
    put(cam, "int", 8, format == "binary_big_endian");
    put(cam, "float", 1.5, format == "binary_big_endian");
    file.insert(body, cam);
    const GaussianModel m = read_ply(write_bytes(dir / (format + ".ply"), file));
    ASSERT_EQ(m.size(), 3u) << format;
    EXPECT_EQ(m.sh_degree, 2);
    for (int g = 0; g < 3; ++g) {
      const auto& row = rows[g];
      auto value = [&](const std::string& name) {
        for (std::size_t i = 0; i < props.size(); ++i)
          if (props[i].name == name) return static_cast<float>(row[i]);
        return std::numeric_limits<float>::quiet_NaN();
      };
      EXPECT_EQ(m.positions[3 * g + 1], value("y")) << format;
      EXPECT_EQ(m.opacity_logits[g], value("opacity")) << format;
      EXPECT_EQ(m.rotations[4 * g], value("rot_0")) << format;
      EXPECT_EQ(m.log_scales[3 * g + 2], value("scale_2")) << format;
      EXPECT_EQ(m.sh_dc[3 * g + 1], value("f_dc_1")) << format;
      EXPECT_EQ(m.rest(g, 2, 8), value("f_rest_23")) << format;
      EXPECT_EQ(m.rest(g, 1, 1), value("f_rest_8")) << format;
    }
  }
}

TEST(SplatPly, MalformedFilesGiveOneLineNamingTheFile) {
  const fs::path dir = testkit::temp_dir("ply");
  const auto props = standard_props(1);
  std::vector<std::vector<double>> rows = {standard_row(props, 0), standard_row(props, 1)};
  const std::string good = make_ply("binary_little_endian", props, rows);
  ASSERT_NO_THROW(read_ply(write_bytes(dir / "good.ply", good)));

  expect_file_error(dir / "missing.ply", "not found");
  expect_file_error(dir, "directory");
  expect_file_error(write_bytes(dir / "magic.ply", "PLY\n" + good.substr(4)), "not a PLY file");
  expect_file_error(write_bytes(dir / "png.ply", std::string("\x89PNG\r\n\x1a\n", 8) + std::string(5000, 'x')), "not a PLY file");
  expect_file_error(write_bytes(dir / "empty.ply", ""), "not a PLY file");
  expect_file_error(write_bytes(dir / "noend.ply", "ply\nformat binary_little_endian 1.0\nelement vertex 1\n"), "end_header");
  expect_file_error(write_bytes(dir / "format.ply", make_ply("binary_middle_endian", props, {})), "format");
  expect_file_error(write_bytes(dir / "truncated.ply", good.substr(0, good.size() - 5)), "truncated");
  expect_file_error(write_bytes(dir / "headeronly.ply", good.substr(0, good.find("end_header\n") + 11)), "truncated");
  expect_file_error(write_bytes(dir / "huge.ply", make_ply("binary_little_endian", props, rows, 1000000000000L)), "truncated");
  expect_file_error(write_bytes(dir / "extra.ply", make_ply("binary_little_endian", props, rows, 1)), "vertex count mismatch");
  expect_file_error(write_bytes(dir / "ascii_extra.ply", make_ply("ascii", props, rows, 1)), "vertex count mismatch");
  expect_file_error(write_bytes(dir / "ascii_short.ply", make_ply("ascii", props, rows, 3)), "truncated");
  std::string garbage = make_ply("ascii", props, rows);
  garbage.replace(garbage.rfind("0.125"), 5, "0.1x5");
  expect_file_error(write_bytes(dir / "ascii_garbage.ply", garbage), "not a number");

  for (const std::string name : {"x", "f_dc_2", "opacity", "scale_1", "rot_3"}) {
    auto fewer = props;
    std::erase_if(fewer, [&](const Prop& p) { return p.name == name; });
    std::vector<std::vector<double>> frows = {standard_row(fewer, 0)};
    expect_file_error(write_bytes(dir / ("no_" + name + ".ply"), make_ply("binary_little_endian", fewer, frows)),
                      "missing vertex property '" + name + "'");
    auto typed = props;
    for (auto& p : typed)
      if (p.name == name) p.type = "double";
    expect_file_error(write_bytes(dir / ("double_" + name + ".ply"), make_ply("binary_little_endian", typed, rows)),
                      "'" + name + "' has type double, expected float");
  }
  {  // 10 f_rest is no SH degree; a gap in f_rest neither.
    auto odd = props;
    odd.push_back({"float", "f_rest_9"});
    std::vector<std::vector<double>> orows = {standard_row(odd, 0)};
    expect_file_error(write_bytes(dir / "rest10.ply", make_ply("binary_little_endian", odd, orows)), "SH degree");
    auto gap = standard_props(2);
    std::erase_if(gap, [](const Prop& p) { return p.name == "f_rest_5"; });
    std::vector<std::vector<double>> grows = {standard_row(gap, 0)};
    expect_file_error(write_bytes(dir / "restgap.ply", make_ply("binary_little_endian", gap, grows)), "f_rest_5");
  }
  {  // NaN and infinity in binary and ascii, zero quaternion.
    auto bad = rows;
    bad[1][4] = std::numeric_limits<double>::quiet_NaN();  // ny: ignored property, fine
    EXPECT_NO_THROW(read_ply(write_bytes(dir / "nan_normal.ply", make_ply("binary_little_endian", props, bad))));
    bad[1][1] = std::numeric_limits<double>::quiet_NaN();  // y
    expect_file_error(write_bytes(dir / "nan.ply", make_ply("binary_little_endian", props, bad)), "vertex 1: property 'y' is NaN");
    expect_file_error(write_bytes(dir / "nan_ascii.ply", make_ply("ascii", props, bad)), "vertex 1: property 'y' is NaN");
    bad = rows;
    bad[0][6] = std::numeric_limits<double>::infinity();  // f_dc_0
    expect_file_error(write_bytes(dir / "inf.ply", make_ply("binary_little_endian", props, bad)), "infinite");
    bad = rows;
    for (std::size_t i = 0; i < props.size(); ++i)
      if (props[i].name.rfind("rot_", 0) == 0) bad[0][i] = 0;
    expect_file_error(write_bytes(dir / "zeroquat.ply", make_ply("binary_little_endian", props, bad)), "quaternion is zero");
  }
  {  // Header structure problems.
    expect_file_error(write_bytes(dir / "novertex.ply", "ply\nformat ascii 1.0\nelement face 0\nproperty float x\nend_header\n"),
                      "no vertex element");
    expect_file_error(write_bytes(dir / "badcount.ply", "ply\nformat ascii 1.0\nelement vertex -3\nend_header\n"), "element count");
    expect_file_error(write_bytes(dir / "badtype.ply", "ply\nformat ascii 1.0\nelement vertex 0\nproperty float128 x\nend_header\n"),
                      "unknown property type");
    expect_file_error(write_bytes(dir / "noformat.ply", "ply\nelement vertex 0\nend_header\n"), "no format line");
    auto dup = props;
    dup.push_back({"float", "x"});
    expect_file_error(write_bytes(dir / "dup.ply", make_ply("binary_little_endian", dup, {})), "duplicate property 'x'");
  }
}

TEST(SplatPly, WriteRejectsInvalidModelsAndLeavesNothing) {
  const fs::path dir = testkit::temp_dir("ply");
  GaussianModel m = random_scene(3, 4, 1);
  m.log_scales[5] = std::numeric_limits<float>::quiet_NaN();
  try {
    write_ply(dir / "bad.ply", m);
    ADD_FAILURE() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(std::string(e.what()).rfind((dir / "bad.ply").string() + ": ", 0), 0u) << e.what();
    EXPECT_NE(std::string(e.what()).find("Gaussian 1"), std::string::npos) << e.what();
  }
  m = random_scene(3, 4, 1);
  m.sh_rest.pop_back();
  EXPECT_THROW(write_ply(dir / "bad.ply", m), Error);
  EXPECT_TRUE(testkit::list_files(dir).empty());
}

TEST(SplatModel, ValidateAndRandomSceneAreDeterministic) {
  RandomSceneOptions o;
  o.behind_fraction = o.large_fraction = o.small_fraction = o.flat_fraction = o.border_fraction = 0.1;
  const GaussianModel a = random_scene(42, 1000, 3, o), b = random_scene(42, 1000, 3, o);
  EXPECT_NO_THROW(a.validate());
  expect_models_identical(a, b);
  EXPECT_NE(random_scene(43, 1000, 3, o).positions, a.positions);
  int flat = 0;
  for (float s : a.log_scales) flat += s == -20.0f;
  EXPECT_GT(flat, 50);
  EXPECT_LT(flat, 150);

  GaussianModel bad = a;
  bad.sh_degree = 4;
  EXPECT_THROW(bad.validate(), Error);
  bad = a;
  bad.rotations.resize(bad.rotations.size() - 4);
  EXPECT_THROW(bad.validate(), Error);
  bad = a;
  bad.opacity_logits[3] = std::numeric_limits<float>::infinity();
  EXPECT_THROW(bad.validate(), Error);
}
