#pragma once
// Progress of a long host stage for the log: "<what> k/n <unit>, S s, ETA T s" about every
// tenth of the way and at the end, the time left estimated from the rate so far.
// step() may be called from several threads.
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <string>

#include "engine/core/stopwatch.hpp"

namespace splatpose {

class Progress {
 public:
  Progress(std::string what, std::size_t total, std::string unit)
      : what_(std::move(what)), unit_(std::move(unit)), total_(total), every_(std::max<std::size_t>(1, total / 10)) {}

  void step() {
    const std::size_t done = ++done_;
    if (done % every_ != 0 && done != total_) return;
    const double s = ms_since(start_) / 1000.0;
    const double left = done < total_ ? s / double(done) * double(total_ - done) : 0.0;
    spdlog::info("{} {}/{} {}, {:.0f} s, ETA {:.0f} s", what_, done, total_, unit_, s, left);
  }

 private:
  const std::string what_, unit_;
  const std::size_t total_, every_;
  std::atomic<std::size_t> done_{0};
  const Clock::time_point start_ = Clock::now();
};

}  // namespace splatpose
