#pragma once
// One exception type for every runtime failure the user should see as a single line.
// The CLI catches it, prints "splatpose: error: <what>" and exits 1.
#include <filesystem>
#include <stdexcept>
#include <string>

namespace splatpose {

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// "<path>: <problem>" — the form every file-related error takes.
[[noreturn]] inline void fail_file(const std::filesystem::path& path, const std::string& problem) {
  throw Error(path.string() + ": " + problem);
}

}  // namespace splatpose
