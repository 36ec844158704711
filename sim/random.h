// The simulator's random numbers: a seeded 64-bit engine and distributions written out here, so
// that a seed gives the same stream with every standard library (std::normal_distribution's
// algorithm is implementation-defined).
#pragma once

#include <cmath>
#include <cstdint>
#include <random>
#include <string_view>

#include "core/random.h"

namespace rtls::sim {

// SplitMix64's finaliser (core/random.h: the project's one generator): decorrelates seeds that
// differ in a few bits.
using core::MixSeed;

// FNV-1a of a tag's id, so that a tag's streams depend on its id, not on its place in a list.
inline std::uint64_t HashId(std::string_view id) {
  std::uint64_t h = 0xCBF29CE484222325ull;
  for (char c : id) {
    h ^= static_cast<unsigned char>(c);
    h *= 0x100000001B3ull;
  }
  return h;
}

class Random {
 public:
  explicit Random(std::uint64_t seed = 1) : engine_(MixSeed(seed)) {}

  // Uniform in [0, 1).
  double Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // Uniform integer in [0, n) for n > 0.
  int Index(int n) {
    const int k = static_cast<int>(Uniform() * n);
    return k < n ? k : n - 1;
  }
  bool Chance(double p) { return Uniform() < p; }
  // Box-Muller, one value per call (no cached second value: the stream stays position-independent).
  double Normal(double sigma = 1.0) {
    const double u1 = 1.0 - Uniform();  // (0, 1]
    const double u2 = Uniform();
    return sigma * std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }
  double Exponential(double mean) { return -mean * std::log(1.0 - Uniform()); }

 private:
  std::mt19937_64 engine_;
};

}  // namespace rtls::sim
