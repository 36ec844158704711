// The coplanar-anchor (ceiling) solve per fix: x, y and the height below 4 or 8 anchors at one
// height, plain and with the robust path, and with one NLOS range that the robust path drops.
// Inputs are precomputed (seeded) so that only the solve is timed.
#include <benchmark/benchmark.h>

#include <random>
#include <vector>

#include "core/height_solver.h"

namespace rtls::core {
namespace {

constexpr int kEpochs = 1024;

std::vector<std::vector<RangeObservation>> MakeEpochs(int n_anchors, bool nlos) {
  std::vector<Vec3> anchors = {{0, 0, 6},   {30, 0, 6},  {30, 20, 6}, {0, 20, 6},
                               {15, -1, 6}, {31, 10, 6}, {15, 21, 6}, {-1, 10, 6}};
  anchors.resize(static_cast<size_t>(n_anchors));
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> ux(2, 28), uy(2, 18), uz(0.1, 2.1);
  std::normal_distribution<double> gauss(0.0, 0.05);
  std::vector<std::vector<RangeObservation>> epochs(kEpochs);
  for (auto& e : epochs) {
    const Vec3 p(ux(rng), uy(rng), uz(rng));
    for (const Vec3& a : anchors)
      e.push_back(RangeObservation{a, (p - a).norm() + gauss(rng), 0.05});
    if (nlos) e[1].range += 1.5;
  }
  return epochs;
}

void BM_SolveToaHeight(benchmark::State& state) {
  const int n = static_cast<int>(state.range(0));
  const bool robust = state.range(1) != 0;
  const bool nlos = state.range(2) != 0;
  const auto epochs = MakeEpochs(n, nlos);
  SolverOptions options;
  options.rejection = robust ? OutlierRejection::kAuto : OutlierRejection::kNone;
  HeightSolverOptions ho;
  ho.prior_z = 1.0;
  ho.prior_sigma = 1.5;
  size_t i = 0;
  for (auto _ : state) {
    benchmark::DoNotOptimize(SolveToaHeight(epochs[i].data(), n, options, ho));
    i = (i + 1) % epochs.size();
  }
  state.SetItemsProcessed(state.iterations());
}
// {anchors, robust, one NLOS range}
BENCHMARK(BM_SolveToaHeight)->Args({4, 0, 0})->Args({8, 0, 0})->Args({8, 1, 0})->Args({8, 1, 1});

}  // namespace
}  // namespace rtls::core

BENCHMARK_MAIN();
