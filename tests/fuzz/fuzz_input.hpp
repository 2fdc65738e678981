#pragma once
// Shared by the libFuzzer targets: each writes the fuzzer's bytes to files in a folder of
// its own and calls a reader on them, as a user's corrupt file would reach it. A reader
// may refuse the input only with splatpose::Error (one line naming the file); any other
// exception, a crash or a sanitizer report is a finding.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>
#include <string_view>

#include "engine/core/error.hpp"

namespace splatpose::fuzz {

// A folder for this process's inputs, made once and removed at exit.
inline const std::filesystem::path& scratch() {
  static const std::filesystem::path dir = [] {
    std::filesystem::path d = std::filesystem::temp_directory_path() / ("splatpose-fuzz-" + std::to_string(::getpid()));
    std::filesystem::create_directories(d);
    std::atexit([] {
      std::error_code ec;
      std::filesystem::remove_all(std::filesystem::temp_directory_path() /
                                      ("splatpose-fuzz-" + std::to_string(::getpid())),
                                  ec);
    });
    return d;
  }();
  return dir;
}

inline void write_bytes(const std::filesystem::path& path, std::string_view bytes) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), std::streamsize(bytes.size()));
}

// Runs `read`; Error is the expected refusal, anything else aborts (a finding).
template <class F>
void expect_error_or_success(F&& read) {
  try {
    read();
  } catch (const Error&) {
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: an exception other than splatpose::Error escaped: %s\n", e.what());
    std::abort();
  }
}

// The common target: the input as file `name` in the scratch folder, handed to `read`.
template <class F>
int feed_file(const std::uint8_t* data, std::size_t size, const char* name, F&& read) {
  const std::filesystem::path path = scratch() / name;
  write_bytes(path, {reinterpret_cast<const char*>(data), size});
  expect_error_or_success([&] { read(path); });
  return 0;
}

// Splits one input into two files' contents at the first "\n--8<--\n", so a target can
// fuzz a pair (model.json and references.bin; checkpoint.json and its state).
inline std::pair<std::string_view, std::string_view> split_two(std::string_view all) {
  constexpr std::string_view kCut = "\n--8<--\n";
  const std::size_t at = all.find(kCut);
  if (at == std::string_view::npos) return {all, {}};
  return {all.substr(0, at), all.substr(at + kCut.size())};
}

}  // namespace splatpose::fuzz
