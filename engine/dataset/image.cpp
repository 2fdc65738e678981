#include "engine/dataset/image.hpp"

#include <OpenImageIO/imagebuf.h>
#include <OpenImageIO/imagebufalgo.h>
#include <OpenImageIO/filesystem.h>
#include <OpenImageIO/imageio.h>

#include <algorithm>
#include <map>
#include <set>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <iterator>

#include "engine/core/atomic_file.hpp"
#include "engine/core/error.hpp"

namespace splatpose {
namespace fs = std::filesystem;

namespace {

// OpenImageIO messages may span lines; ours are one line each.
std::string one_line(std::string s) {
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  while (!s.empty() && s.back() == ' ') s.pop_back();
  return s;
}

std::uint32_t crc32(const unsigned char* data, std::size_t n, std::uint32_t crc = 0xffffffffu) {
  for (std::size_t i = 0; i < n; ++i) {
    crc ^= data[i];
    for (int k = 0; k < 8; ++k) crc = (crc >> 1) ^ (0xedb88320u & (0u - (crc & 1u)));
  }
  return crc;
}

std::uint32_t be32(const unsigned char* p) { return (std::uint32_t(p[0]) << 24) | (p[1] << 16) | (p[2] << 8) | p[3]; }

// Walks the chunks of a PNG file and checks lengths, CRCs and the final IEND, so that a
// truncated or damaged file is reported precisely (and before libpng, which prints its
// own complaints to stderr, sees it).
void check_png_structure(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  static const unsigned char signature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
  if (bytes.size() < 8 || !std::equal(signature, signature + 8, bytes.begin())) fail_file(path, "not a PNG file (bad signature)");
  std::size_t pos = 8;
  bool first = true;
  while (true) {
    if (bytes.size() - pos < 12) fail_file(path, "truncated PNG (file ends inside a chunk)");
    const std::uint32_t length = be32(&bytes[pos]);
    if (length > bytes.size() - pos - 12) fail_file(path, "truncated PNG (file ends inside a chunk)");
    const unsigned char* type = &bytes[pos + 4];
    const std::string name(reinterpret_cast<const char*>(type), 4);
    if (first && name != "IHDR") fail_file(path, "corrupt PNG (first chunk is not IHDR)");
    first = false;
    const std::uint32_t crc = crc32(type, 4 + std::size_t(length)) ^ 0xffffffffu;
    if (crc != be32(type + 4 + length)) fail_file(path, "corrupt PNG (checksum mismatch in chunk " + name + ")");
    pos += 12 + std::size_t(length);
    if (name == "IEND") return;
  }
}

bool has_png_extension(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
  return ext == ".png";
}

}  // namespace

ImageShape read_image_shape(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) fail_file(path, "file not found");
  if (has_png_extension(path)) check_png_structure(path);
  auto in = OIIO::ImageInput::open(path.string());
  if (!in) fail_file(path, "cannot read image (" + one_line(OIIO::geterror()) + ")");
  ImageShape shape{in->spec().width, in->spec().height, in->spec().nchannels};
  in->close();
  return shape;
}

std::int64_t max_image_pixels() {
  const char* env = std::getenv("SPLATPOSE_MAX_IMAGE_PIXELS");
  if (!env || !*env) return kDefaultMaxImagePixels;
  char* end = nullptr;
  const long long v = std::strtoll(env, &end, 10);
  if (*end != '\0' || v <= 0) throw Error(std::string("SPLATPOSE_MAX_IMAGE_PIXELS must be a positive integer, not '") + env + "'");
  return v;
}

Image read_image(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) fail_file(path, "file not found");
  if (has_png_extension(path)) check_png_structure(path);
  auto in = OIIO::ImageInput::open(path.string());
  if (!in) {
    std::string why = one_line(OIIO::geterror());
    fail_file(path, "cannot read image" + (why.empty() ? std::string() : " (" + why + ")"));
  }
  const OIIO::ImageSpec& spec = in->spec();
  if (spec.width <= 0 || spec.height <= 0 || spec.nchannels <= 0 || spec.nchannels > 4)
    fail_file(path, "unsupported image shape " + std::to_string(spec.width) + "x" +
                        std::to_string(spec.height) + "x" + std::to_string(spec.nchannels));
  // The header is read before a pixel is allocated: a tiny file may claim 100000 x 100000.
  const std::int64_t pixels = std::int64_t(spec.width) * spec.height, cap = max_image_pixels();
  if (pixels > cap)
    fail_file(path, "is " + std::to_string(spec.width) + "x" + std::to_string(spec.height) + " (" +
                        std::to_string(pixels) + " pixels), above the limit of " + std::to_string(cap) +
                        " (raise it with SPLATPOSE_MAX_IMAGE_PIXELS)");
  Image image(spec.width, spec.height, spec.nchannels);
  if (!in->read_image(0, 0, 0, spec.nchannels, OIIO::TypeDesc::FLOAT, image.pixels.data())) {
    std::string why = one_line(in->geterror());
    fail_file(path, "corrupt image data" + (why.empty() ? std::string() : " (" + why + ")"));
  }
  in->close();
  for (float& v : image.pixels)
    if (!std::isfinite(v)) fail_file(path, "image contains NaN or Inf");
  return image;
}

Image to_rgb_over(const Image& image, float background) {
  if (image.channels == 3) return image;
  Image out(image.width, image.height, 3);
  for (int y = 0; y < image.height; ++y)
    for (int x = 0; x < image.width; ++x) {
      if (image.channels == 4) {
        float a = image.at(x, y, 3);
        for (int c = 0; c < 3; ++c) out.at(x, y, c) = image.at(x, y, c) * a + background * (1.0f - a);
      } else {
        // 1 channel grey, or 2 channels grey + alpha.
        float a = image.channels == 2 ? image.at(x, y, 1) : 1.0f;
        float g = image.at(x, y, 0) * a + background * (1.0f - a);
        for (int c = 0; c < 3; ++c) out.at(x, y, c) = g;
      }
    }
  return out;
}

static OIIO::ImageSpec spec_of(const Image& image, OIIO::TypeDesc type) {
  return OIIO::ImageSpec(image.width, image.height, image.channels, type);
}

Image resize_image(const Image& image, int width, int height) {
  if (width == image.width && height == image.height) return image;
  OIIO::ImageBuf src(spec_of(image, OIIO::TypeDesc::FLOAT), const_cast<float*>(image.pixels.data()));
  OIIO::ImageSpec dst_spec = spec_of(image, OIIO::TypeDesc::FLOAT);
  dst_spec.width = width;
  dst_spec.height = height;
  // The display window too: resize maps src's full window onto dst's, so a stale one
  // would crop instead of scale.
  dst_spec.full_width = width;
  dst_spec.full_height = height;
  OIIO::ImageBuf dst(dst_spec);
  if (!OIIO::ImageBufAlgo::resize(dst, src)) throw Error("image resize failed: " + one_line(dst.geterror()));
  Image out(width, height, image.channels);
  dst.get_pixels(OIIO::ROI::All(), OIIO::TypeDesc::FLOAT, out.pixels.data());
  return out;
}

static void write_with_oiio(const fs::path& path, const Image& image, OIIO::TypeDesc file_type,
                            const void* data, OIIO::TypeDesc data_type) {
  // Encoded in memory, then written with checked writes: OpenImageIO's writers (PNG's
  // among them) do not all notice a failed write to a full disk, and would leave an empty
  // or truncated file to be renamed into place.
  std::vector<unsigned char> encoded;
  OIIO::Filesystem::IOVecOutput memory(encoded);
  auto out = OIIO::ImageOutput::create(path.string(), &memory);
  if (!out) fail_file(path, "no image writer for this extension");
  if (!out->supports("ioproxy")) fail_file(path, "this image format cannot be written (no in-memory writer)");
  OIIO::ImageSpec spec = spec_of(image, file_type);
  if (!out->open(path.string(), spec)) fail_file(path, "cannot encode (" + one_line(out->geterror()) + ")");
  if (!out->write_image(data_type, data)) fail_file(path, "cannot encode (" + one_line(out->geterror()) + ")");
  if (!out->close()) fail_file(path, "cannot encode (" + one_line(out->geterror()) + ")");
  write_file_atomically(path, {encoded.data(), encoded.size()});
}

void write_png(const fs::path& path, const Image& image) {
  if (image.empty()) fail_file(path, "refusing to write an empty image");
  std::vector<std::uint8_t> bytes(image.pixels.size());
  for (size_t i = 0; i < bytes.size(); ++i) {
    float v = std::clamp(image.pixels[i], 0.0f, 1.0f);
    bytes[i] = static_cast<std::uint8_t>(std::lround(v * 255.0f));
  }
  write_with_oiio(path, image, OIIO::TypeDesc::UINT8, bytes.data(), OIIO::TypeDesc::UINT8);
}

void write_float_image(const fs::path& path, const Image& image) {
  if (image.empty()) fail_file(path, "refusing to write an empty image");
  write_with_oiio(path, image, OIIO::TypeDesc::FLOAT, image.pixels.data(), OIIO::TypeDesc::FLOAT);
}

namespace {

// Names are output paths (heatmaps/<name>), so two inputs must not share one. The same file
// given twice is kept once; a name shared by different files takes folders from the
// file's own path, one at a time, until it is unique ("0.png" -> "Burrs/0.png").
void make_names_unique(std::vector<fs::path>& files, std::vector<std::string>& names) {
  std::vector<fs::path> canonical;
  std::set<fs::path> seen;
  std::vector<fs::path> kept_files;
  std::vector<std::string> kept_names;
  for (std::size_t i = 0; i < files.size(); ++i) {
    std::error_code ec;
    fs::path c = fs::weakly_canonical(files[i], ec);
    if (ec) c = fs::absolute(files[i]).lexically_normal();
    if (!seen.insert(c).second) continue;
    canonical.push_back(c);
    kept_files.push_back(files[i]);
    kept_names.push_back(names[i]);
  }
  files = std::move(kept_files);
  names = std::move(kept_names);
  for (bool changed = true; changed;) {
    changed = false;
    std::map<std::string, std::vector<std::size_t>> by_name;
    for (std::size_t i = 0; i < names.size(); ++i) by_name[names[i]].push_back(i);
    for (const auto& [name, group] : by_name) {
      if (group.size() < 2) continue;
      for (std::size_t i : group) {
        // The last k + 1 components of the canonical path, k = components in the name now.
        const std::vector<fs::path> parts(canonical[i].begin(), canonical[i].end());
        const fs::path now(names[i]);
        const std::size_t k = std::size_t(std::distance(now.begin(), now.end()));
        if (k + 1 > parts.size() - 1) continue;  // nothing left above (the root itself is not a name)
        fs::path longer;
        for (std::size_t j = parts.size() - k - 1; j < parts.size(); ++j) longer /= parts[j];
        names[i] = longer.generic_string();
        changed = true;
      }
    }
  }
}

}  // namespace

static std::string lower_extension(const fs::path& path) {
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return ext;
}

bool is_image_file(const fs::path& path) {
  const std::string ext = lower_extension(path);
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".tif" || ext == ".tiff";
}

fs::path output_name(const std::string& name, const std::string& extension) {
  fs::path out(name);
  if (lower_extension(out) == ".png") return out.replace_extension(extension);
  out += extension;
  return out;
}

void collect_images(const std::vector<std::string>& paths, std::vector<fs::path>& files, std::vector<std::string>& names) {
  for (const std::string& p : paths) {
    std::error_code ec;
    const fs::path path(p);
    if (fs::is_directory(path, ec)) {
      std::vector<fs::path> found;
      for (auto it = fs::recursive_directory_iterator(path, ec); !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
        if (!it->is_regular_file()) continue;
        if (is_image_file(it->path())) found.push_back(it->path());
      }
      if (ec) fail_file(path, "cannot be listed (" + ec.message() + ")");
      std::sort(found.begin(), found.end());
      if (found.empty()) fail_file(path, "contains no images (PNG, JPEG or TIFF)");
      for (const fs::path& f : found) {
        files.push_back(f);
        names.push_back(fs::relative(f, path).generic_string());
      }
    } else if (fs::exists(path, ec)) {
      files.push_back(path);
      names.push_back(path.filename().string());
    } else {
      fail_file(path, "no such file or directory");
    }
  }
  make_names_unique(files, names);
}


}  // namespace splatpose
