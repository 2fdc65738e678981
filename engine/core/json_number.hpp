#pragma once
// Integers read from JSON files. nlohmann's get<int>() of a float, or of an integer outside
// the target type, is a cast with undefined behaviour (a fuzzer found one): read integer
// fields through json_integer instead.
#include <cmath>
#include <cstdint>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <type_traits>

#include "engine/core/error.hpp"

namespace splatpose {

// `v` as T when it is a number with an integral value that T holds (300 and 300.0 alike);
// otherwise Error("<file>: <field> is not an integer that fits ...").
template <class T>
T json_integer(const nlohmann::json& v, const std::filesystem::path& file, const std::string& field) {
  static_assert(std::is_integral_v<T>);
  using limits = std::numeric_limits<T>;
  if (v.is_number_unsigned()) {
    const std::uint64_t u = v.get<std::uint64_t>();
    if (u <= std::uint64_t(limits::max())) return T(u);
  } else if (v.is_number_integer()) {
    const std::int64_t i = v.get<std::int64_t>();
    if constexpr (std::is_signed_v<T>) {
      if (i >= std::int64_t(limits::min()) && i <= std::int64_t(limits::max())) return T(i);
    } else {
      if (i >= 0 && std::uint64_t(i) <= std::uint64_t(limits::max())) return T(i);
    }
  } else if (v.is_number_float()) {
    // Exactly representable integers only (|d| < 2^53), then the type's own range.
    const double d = v.get<double>();
    if (std::isfinite(d) && d == std::floor(d) && std::abs(d) < 9007199254740992.0 && d >= double(limits::min()) &&
        d <= double(limits::max()))
      return T(d);
  }
  fail_file(file, field + " is not an integer that fits (" + v.dump() + ")");
}

}  // namespace splatpose
