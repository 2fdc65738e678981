#pragma once
// An exclusive lock on a folder for the life of the object: `DIR/.lock`, flock(2). The
// kernel drops it when the process ends, kill -9 included, so a crashed run never leaves
// a folder locked; a second run on the same folder fails at once instead of mixing files.
#include <filesystem>

namespace splatpose {

class FolderLock {
 public:
  // Creates DIR (and parents) if missing. Throws Error naming DIR when another process
  // holds the lock or the lock file cannot be made.
  explicit FolderLock(const std::filesystem::path& dir);
  ~FolderLock();
  FolderLock(const FolderLock&) = delete;
  FolderLock& operator=(const FolderLock&) = delete;

  static std::filesystem::path lock_path(const std::filesystem::path& dir) { return dir / ".lock"; }

 private:
  int fd_ = -1;
};

}  // namespace splatpose
