#pragma once
// Deterministic random numbers for the generator. Every image and every decision draws
// from a stream keyed by (seed, purpose, index, ...), never from shared state, so output
// is the same whatever the thread count or scheduling. Own arithmetic (no <random>
// distributions) so the numbers do not depend on the standard library either.
#include <cmath>
#include <cstdint>
#include <initializer_list>

namespace splatpose::synth {

inline std::uint64_t splitmix64(std::uint64_t x) {
  x += 0x9e3779b97f4a7c15ull;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
  return x ^ (x >> 31);
}

// Hash of a key sequence, e.g. stream_key({seed, kQueryStream, type, n, attempt}).
inline std::uint64_t stream_key(std::initializer_list<std::uint64_t> parts) {
  std::uint64_t h = 0x243f6a8885a308d3ull;
  for (std::uint64_t p : parts) h = splitmix64(h ^ splitmix64(p));
  return h;
}

class Rng {
 public:
  explicit Rng(std::uint64_t key) : state_(splitmix64(key)) {}
  std::uint64_t next() { return splitmix64(state_++); }
  // [0, 1) with 53 random bits.
  double uniform() { return double(next() >> 11) * (1.0 / 9007199254740992.0); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // Integer in [lo, hi] inclusive.
  int range(int lo, int hi) { return lo + int(next() % std::uint64_t(hi - lo + 1)); }
  bool chance(double p) { return uniform() < p; }
  // Log-uniform in [lo, hi]: for sizes, whose spread is multiplicative.
  double log_uniform(double lo, double hi) { return lo * std::exp(std::log(hi / lo) * uniform()); }

 private:
  std::uint64_t state_;
};

}  // namespace splatpose::synth
