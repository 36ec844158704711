// The project's one seeded random generator: SplitMix64 (Steele, Lea, Flood 2014). Small, fast,
// allocation-free and the same stream with every standard library; the solvers' RANSAC draws from
// it, and the simulator seeds its engines with its finaliser (sim/random.h).
#pragma once

#include <cstdint>

namespace rtls::core {

// SplitMix64's finaliser: decorrelates seeds that differ in a few bits.
inline std::uint64_t MixSeed(std::uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

class SplitMix64 {
 public:
  explicit SplitMix64(std::uint64_t seed) : state_(seed) {}
  // The next 64 random bits: the finaliser of a Weyl sequence.
  std::uint64_t Next() {
    const std::uint64_t x = state_;
    state_ += 0x9E3779B97F4A7C15ull;
    return MixSeed(x);
  }
  // Uniform integer in [0, n) for n > 0 (modulo bias below 2^-50 for n <= 2^14: irrelevant here).
  int Below(int n) { return static_cast<int>(Next() % static_cast<std::uint64_t>(n)); }
  // Uniform in [0, 1).
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }

 private:
  std::uint64_t state_;
};

}  // namespace rtls::core
