#pragma once
// SHA-256 (FIPS 180-4), for recording which weights file a model was calibrated with.
#include <filesystem>
#include <string>
#include <string_view>

namespace splatpose {

// Lower-case hex digest of `bytes`.
std::string sha256_hex(std::string_view bytes);
// Lower-case hex digest of a file's contents, read in chunks; Error("<path>: ...") when it
// cannot be read.
std::string sha256_file_hex(const std::filesystem::path& path);

}  // namespace splatpose
