#include "engine/core/atomic_file.hpp"

#include <atomic>

#include <fcntl.h>
#include <signal.h>
#include <unistd.h>

#include <cctype>
#include <cerrno>
#include <cstring>
#include <vector>
#include <fstream>
#include <sstream>

#include "engine/core/error.hpp"

namespace splatpose {
namespace fs = std::filesystem;

namespace {

// Flushes `file` to the disk, so that the rename publishes complete data (and a write
// error the kernel deferred, e.g. ENOSPC at writeback, surfaces here).
void sync_file(const fs::path& file) {
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) fail_file(file, std::string("cannot reopen to flush: ") + std::strerror(errno));
  const int rc = ::fsync(fd), err = errno;
  ::close(fd);
  if (rc != 0) fail_file(file, std::string("write failed: ") + std::strerror(err));
}

// The pid in "<name>.tmp-<pid>..." or "<name>.synth-tmp-<pid>", 0 if the name has none.
pid_t temporary_owner(const std::string& name) {
  for (const char* marker : {".tmp-", ".synth-tmp-"}) {
    const std::size_t at = name.rfind(marker);
    if (at == std::string::npos || at == 0) continue;
    std::size_t i = at + std::strlen(marker);
    long pid = 0;
    const std::size_t digits = i;
    while (i < name.size() && std::isdigit(static_cast<unsigned char>(name[i])) && pid < (1L << 30))
      pid = pid * 10 + (name[i++] - '0');
    if (i > digits && (i == name.size() || name[i] == '.')) return pid_t(pid);
  }
  return 0;
}

bool process_is_gone(pid_t pid) { return pid > 0 && ::kill(pid, 0) != 0 && errno == ESRCH; }

}  // namespace

void write_atomically(const fs::path& path, const std::function<void(const fs::path&)>& write) {
  std::error_code ec;
  if (path.has_parent_path()) {
    fs::create_directories(path.parent_path(), ec);
    if (ec) fail_file(path.parent_path(), "cannot create directory: " + ec.message());
  }
  // Keep the extension last so writers that pick a format by extension still work.
  // The pid (which the sweep of stale temporaries reads) and a per-process counter, so two
  // threads writing the same file never share a temporary.
  static std::atomic<unsigned> counter{0};
  fs::path tmp = path;
  tmp.replace_filename(path.stem().string() + ".tmp-" + std::to_string(::getpid()) + "." +
                       std::to_string(counter++) + path.extension().string());
  try {
    write(tmp);
    sync_file(tmp);
  } catch (...) {
    fs::remove(tmp, ec);
    throw;
  }
  fs::rename(tmp, path, ec);
  if (ec) {
    const std::string why = ec.message();  // before remove() reuses ec
    fs::remove(tmp, ec);
    fail_file(path, "cannot rename temporary file into place: " + why);
  }
}

void write_file_atomically(const fs::path& path, std::span<const std::uint8_t> bytes) {
  // POSIX calls rather than a stream: every short write and the close are checked, and
  // the error names its cause (no space, file too large).
  write_atomically(path, [&](const fs::path& tmp) {
    const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd < 0) fail_file(path, std::string("cannot open for writing: ") + std::strerror(errno));
    std::size_t done = 0;
    while (done < bytes.size()) {
      const ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        const int err = n < 0 ? errno : ENOSPC;
        ::close(fd);
        fail_file(path, std::string("write failed: ") + std::strerror(err));
      }
      done += std::size_t(n);
    }
    if (::close(fd) != 0) fail_file(path, std::string("write failed: ") + std::strerror(errno));
  });
}

void write_text_atomically(const fs::path& path, std::string_view text) {
  write_file_atomically(path, {reinterpret_cast<const std::uint8_t*>(text.data()), text.size()});
}

std::size_t remove_stale_temporaries(const fs::path& dir, bool recursive, std::string_view prefix) {
  std::size_t removed = 0;
  std::error_code ec;
  std::vector<fs::path> subfolders;
  for (const fs::directory_entry& e : fs::directory_iterator(dir, ec)) {
    const std::string name = e.path().filename().string();
    const pid_t owner = temporary_owner(name);
    if (owner != 0 && name.rfind(prefix, 0) == 0) {
      if (process_is_gone(owner) && fs::remove_all(e.path(), ec) > 0) ++removed;
      continue;
    }
    if (recursive && e.is_directory(ec) && !e.is_symlink(ec)) subfolders.push_back(e.path());
  }
  for (const fs::path& sub : subfolders) removed += remove_stale_temporaries(sub, true, prefix);
  return removed;
}

std::string read_text_file(const fs::path& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) fail_file(path, "file not found");
  if (fs::is_directory(path, ec)) fail_file(path, "is a directory, expected a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) fail_file(path, "cannot open for reading");
  std::ostringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace splatpose
