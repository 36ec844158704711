// Ceres problems per second: the single-epoch reference TOA solve (2D, 3D; 4, 8, 16 anchors) and
// the static batch over a dwell of 100 / 1000 epochs of 8 anchors. Simulated LOS ranges, fixed
// seed.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "core/batch/static_batch.h"
#include "core/batch/toa_ceres.h"

namespace {

using rtls::core::RangeObservation;
using rtls::core::Vec3;

// Anchors on a ring of radius 15 m around (15, 15), alternating 3 m and 5 m high (3D observable).
std::vector<Vec3> Ring(int n) {
  std::vector<Vec3> a;
  for (int i = 0; i < n; ++i) {
    const double phi = 2.0 * M_PI * i / n;
    a.emplace_back(15.0 + 15.0 * std::cos(phi), 15.0 + 15.0 * std::sin(phi), i % 2 ? 5.0 : 3.0);
  }
  return a;
}

std::vector<std::vector<RangeObservation>> Epochs(int anchors, int epochs, const Vec3& p,
                                                  std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.05);
  const auto ring = Ring(anchors);
  std::vector<std::vector<RangeObservation>> out(static_cast<std::size_t>(epochs));
  for (auto& e : out) {
    for (const Vec3& a : ring) e.push_back({a, (p - a).norm() + noise(rng), 0.05, false});
  }
  return out;
}

void BM_ToaCeres2D(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const auto epochs = Epochs(n, 256, Vec3(11.0, 17.0, 1.0), 1);
  rtls::core::SolverOptions options;
  std::size_t k = 0;
  for (auto _ : state) {
    const auto& e = epochs[k++ % epochs.size()];
    benchmark::DoNotOptimize(rtls::core::SolveToaCeres2D(e.data(), n, 1.0, options));
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_ToaCeres2D)->Arg(4)->Arg(8)->Arg(16);

void BM_ToaCeres3D(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const auto epochs = Epochs(n, 256, Vec3(11.0, 17.0, 1.0), 2);
  rtls::core::SolverOptions options;
  std::size_t k = 0;
  for (auto _ : state) {
    const auto& e = epochs[k++ % epochs.size()];
    benchmark::DoNotOptimize(rtls::core::SolveToaCeres3D(e.data(), n, options));
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
}
BENCHMARK(BM_ToaCeres3D)->Arg(4)->Arg(8)->Arg(16);

void BM_StaticBatch2D(benchmark::State& state) {
  const int epochs = static_cast<int>(state.range(0));
  const auto dwell = Epochs(8, epochs, Vec3(9.0, 12.0, 1.0), 3);
  rtls::core::StaticOptions options;
  for (auto _ : state) {
    benchmark::DoNotOptimize(rtls::core::EstimateStaticPosition(dwell, 1.0, options));
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
  state.counters["ranges"] = 8.0 * epochs;
}
BENCHMARK(BM_StaticBatch2D)->Arg(100)->Arg(1000)->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
