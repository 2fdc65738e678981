#pragma once
// Wall-clock timing of host stages (per-stage ms in reports and benchmarks).
#include <chrono>

namespace splatpose {

using Clock = std::chrono::steady_clock;

inline double ms_since(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

}  // namespace splatpose
