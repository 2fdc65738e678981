#pragma once
// Writes that never leave a half-written file under the final name: the data goes to
// "<name>.tmp-<pid>" beside the target and is renamed over it only once complete.
#include <cstdint>
#include <filesystem>
#include <functional>
#include <span>
#include <string_view>

namespace splatpose {

// Calls `write(tmp_path)`, which must create tmp_path and throw if any write fails;
// flushes it to the disk (fsync) and renames it to `path` on success, removes it if
// `write` or the flush fails. Creates missing parent directories.
void write_atomically(const std::filesystem::path& path,
                      const std::function<void(const std::filesystem::path& tmp)>& write);

void write_file_atomically(const std::filesystem::path& path, std::span<const std::uint8_t> bytes);
void write_text_atomically(const std::filesystem::path& path, std::string_view text);

// Removes what writes killed mid-way (kill -9, power loss) left in `dir`: files and
// folders named "<name>.tmp-<pid>..." (write_atomically, SfM) or "<name>.synth-tmp-<pid>"
// whose process no longer runs. Those of a live process (another run) are kept.
// Descends into sub-folders when `recursive`; only names starting with `prefix` count.
// Returns how many entries it removed.
std::size_t remove_stale_temporaries(const std::filesystem::path& dir, bool recursive,
                                     std::string_view prefix = {});

// Reads a whole file; throws Error naming the file if it is missing or unreadable.
std::string read_text_file(const std::filesystem::path& path);

}  // namespace splatpose
