#pragma once
// A fast 64-bit hash of bytes, eight at a time: the fingerprint of a cache's inputs and
// the checksum of its contents, where a chance collision costs a stale cache, not safety
// (sha256.hpp is for identities that are recorded and compared across machines).
#include <cstdint>
#include <cstring>
#include <string_view>

namespace splatpose {

inline std::uint64_t hash64(std::string_view bytes, std::uint64_t h = 0x243f6a8885a308d3ull) {
  auto mix = [&](std::uint64_t w) {
    h ^= w;
    h *= 0x9e3779b97f4a7c15ull;
    h ^= h >> 29;
  };
  std::size_t i = 0;
  for (; i + 8 <= bytes.size(); i += 8) {
    std::uint64_t w;
    std::memcpy(&w, bytes.data() + i, 8);
    mix(w);
  }
  std::uint64_t tail = 0;
  if (i < bytes.size()) std::memcpy(&tail, bytes.data() + i, bytes.size() - i);  // data() may be null when empty
  mix(tail ^ (std::uint64_t(bytes.size()) << 56));
  return h;
}

}  // namespace splatpose
