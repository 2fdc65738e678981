#pragma once
// The project's one random-number generator: splitmix64, small, fast and the same on every
// platform and standard library (std::uniform_*_distribution are not), so a seed names
// the same scene, object, initialisation and view order everywhere.
#include <cmath>
#include <cstdint>
#include <initializer_list>
#include <numbers>

namespace splatpose {

// splitmix64's output function of x: a bijective 64-bit hash.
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

// Draw i is splitmix64(start + i * step).
class Rng {
 public:
  // splitmix64's own sequence from `seed` (start = seed, step = its golden-ratio increment).
  static Rng sequence(std::uint64_t seed) { return Rng(seed, 0x9e3779b97f4a7c15ull); }
  // A keyed stream: consecutive counters from the hash of `key`, so streams of
  // different keys (stream_key) are independent and each can be replayed alone.
  static Rng stream(std::uint64_t key) { return Rng(splitmix64(key), 1); }

  std::uint64_t next() {
    const std::uint64_t x = counter_;
    counter_ += step_;
    return splitmix64(x);
  }
  // [0, 1) with 53 random bits.
  double uniform() { return double(next() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // Integer in [lo, hi] inclusive.
  int range(int lo, int hi) { return lo + int(next() % std::uint64_t(hi - lo + 1)); }
  // Index in [0, n), n > 0.
  std::uint64_t below(std::uint64_t n) { return next() % n; }
  bool chance(double p) { return uniform() < p; }
  // Log-uniform in [lo, hi]: for sizes, whose spread is multiplicative.
  double log_uniform(double lo, double hi) { return lo * std::exp(std::log(hi / lo) * uniform()); }
  double normal() {  // Box-Muller
    const double u1 = 1.0 - uniform();  // (0, 1]
    const double u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
  }
  double sign() { return (next() & 1) ? 1.0 : -1.0; }

 private:
  Rng(std::uint64_t start, std::uint64_t step) : counter_(start), step_(step) {}
  std::uint64_t counter_, step_;
};

}  // namespace splatpose
