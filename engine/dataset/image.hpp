#pragma once
// Images as the rest of splatpose sees them: float samples in [0, 1], row-major,
// channels interleaved, values as stored in the file (sRGB-encoded, no linearisation).
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace splatpose {

struct Image {
  int width = 0;
  int height = 0;
  int channels = 0;
  std::vector<float> pixels;  // width * height * channels

  Image() = default;
  Image(int w, int h, int c, float fill = 0.0f)
      : width(w), height(h), channels(c), pixels(static_cast<size_t>(w) * h * c, fill) {}

  float& at(int x, int y, int c) { return pixels[(static_cast<size_t>(y) * width + x) * channels + c]; }
  float at(int x, int y, int c) const { return pixels[(static_cast<size_t>(y) * width + x) * channels + c]; }
  bool empty() const { return pixels.empty(); }
};

// Reads the header only: (width, height, channels). Same errors as read_image.
struct ImageShape {
  int width = 0, height = 0, channels = 0;
};
ImageShape read_image_shape(const std::filesystem::path& path);

// Reads PNG/JPEG/EXR/... through OpenImageIO (PNG chunk structure and CRCs are checked
// first). Throws Error("<path>: <problem>") for a missing, unreadable or corrupt file, and
// for one whose header claims more than max_image_pixels() pixels (checked before any
// pixel memory is allocated).
Image read_image(const std::filesystem::path& path);

// 100 megapixels (1.6 GB as RGBA float) unless SPLATPOSE_MAX_IMAGE_PIXELS says otherwise.
inline constexpr std::int64_t kDefaultMaxImagePixels = 100'000'000;
std::int64_t max_image_pixels();

// RGBA -> RGB composited over `background` (straight alpha); RGB and grey pass through
// (grey is expanded to RGB).
Image to_rgb_over(const Image& image, float background = 1.0f);

// Bilinear resize with antialiasing when shrinking (OpenImageIO's resize filter).
Image resize_image(const Image& image, int width, int height);

// 8-bit PNG (rounded, clamped), written atomically.
void write_png(const std::filesystem::path& path, const Image& image);

// float32 EXR or TIFF (by extension), written atomically: for maps that must read back exactly.
void write_float_image(const std::filesystem::path& path, const Image& image);

// The photos splatpose reads, by extension (any case): PNG (8 or 16 bit), JPEG, TIFF.
bool is_image_file(const std::filesystem::path& path);

// Where the output for an input named `name` goes: `name` with `extension` (".png", ".exr")
// in place of its own, except that a non-PNG input keeps its own too ("0.jpg" -> "0.jpg.png"),
// so that inputs differing only in format never share an output.
std::filesystem::path output_name(const std::string& name, const std::string& extension);

// Every image below each path (directories recursively, sorted), with display names: the
// path relative to the directory given, or the file name for a file given directly. Names
// are unique: a file given twice is listed once, and names that would collide take
// folders from their own paths until they differ ("Burrs/0.png", "good/0.png").
// Error("<path>: ...") for a path that does not exist or a directory without images.
void collect_images(const std::vector<std::string>& paths, std::vector<std::filesystem::path>& files,
                    std::vector<std::string>& names);

}  // namespace splatpose
