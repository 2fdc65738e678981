#pragma once
// The q-quantile of sorted samples by nearest rank: the smallest value with at least a
// fraction q of the samples at or below it. One rule for bench, serve's /metrics and the
// load script. `sorted` must be ascending and non-empty.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

namespace splatpose {

inline double nearest_rank(const std::vector<double>& sorted, double q) {
  const auto rank = std::size_t(std::ceil(q * double(sorted.size())));
  return sorted[std::clamp<std::size_t>(rank, 1, sorted.size()) - 1];
}

}  // namespace splatpose
