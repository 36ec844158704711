// TDOA fixes per second: the arrivals solver in 2D and 3D with 4, 8 and 16 anchors, on LOS input
// (plain, and with kAuto rejection, which then only pays for its consistency check) and on input
// with 25 % NLOS arrivals (bias 0.3-2 m) under kAuto rejection. Inputs are generated once, seeded.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "core/tdoa_solver.h"

namespace rtls::core {
namespace {

constexpr int kBlinks = 512;
constexpr double kSigma = 0.05;

// n anchors evenly round the perimeter of a 30 m x 20 m hall, alternately at 3 m and 6 m.
std::vector<Vec3> Perimeter(int n) {
  std::vector<Vec3> a;
  const double perimeter = 100.0;
  for (int i = 0; i < n; ++i) {
    double s = perimeter * (i + 0.5) / n;
    Vec3 p;
    if (s < 30.0) {
      p = Vec3(s, 0, 0);
    } else if ((s -= 30.0) < 20.0) {
      p = Vec3(30, s, 0);
    } else if ((s -= 20.0) < 30.0) {
      p = Vec3(30 - s, 20, 0);
    } else {
      p = Vec3(0, 20 - (s - 30.0), 0);
    }
    p.z() = i % 2 == 0 ? 3.0 : 6.0;
    a.push_back(p);
  }
  return a;
}

enum Mode { kLosPlain = 0, kLosRobust = 1, kNlosRobust = 2 };

struct Input {
  std::vector<std::vector<ArrivalObservation>> blinks;
  std::vector<Vec3> truth;
};

Input Make(int n, Mode mode, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(3.0, 27.0);
  std::uniform_real_distribution<double> uy(3.0, 17.0);
  std::normal_distribution<double> noise(0.0, kSigma);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::uniform_real_distribution<double> bias(0.3, 2.0);
  const std::vector<Vec3> anchors = Perimeter(n);
  Input in;
  for (int b = 0; b < kBlinks; ++b) {
    const Vec3 p(ux(rng), uy(rng), 1.0);
    std::vector<ArrivalObservation> obs;
    for (const Vec3& a : anchors) {
      double extra = noise(rng);
      if (mode == kNlosRobust && unit(rng) < 0.25) extra += bias(rng);
      obs.push_back({a, 0.01 + ((p - a).norm() + extra) / kSpeedOfLight, kSigma});
    }
    in.blinks.push_back(obs);
    in.truth.push_back(p);
  }
  return in;
}

// Args: dims (2 or 3), anchors, mode.
void BM_TdoaArrivals(benchmark::State& state) {
  const bool three_d = state.range(0) == 3;
  const int n = static_cast<int>(state.range(1));
  const Mode mode = static_cast<Mode>(state.range(2));
  const Input in = Make(n, mode, 42 + static_cast<std::uint64_t>(n));
  SolverOptions o;
  o.rejection = mode == kLosPlain ? OutlierRejection::kNone : OutlierRejection::kAuto;
  std::size_t k = 0;
  int ok = 0;
  double sum_sq = 0.0;
  for (auto _ : state) {
    const auto& obs = in.blinks[k];
    const Solution s = three_d ? SolveTdoaArrivals3D(obs.data(), n, o)
                               : SolveTdoaArrivals2D(obs.data(), n, 1.0, o);
    benchmark::DoNotOptimize(s);
    if (s.ok()) {
      ++ok;
      sum_sq += (s.pos - in.truth[k]).head<2>().squaredNorm();
    }
    k = (k + 1) % in.blinks.size();
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()));
  state.counters["ok_share"] = static_cast<double>(ok) / static_cast<double>(state.iterations());
  state.counters["rmse_xy_m"] = ok > 0 ? std::sqrt(sum_sq / ok) : 0.0;
}

BENCHMARK(BM_TdoaArrivals)
    ->ArgNames({"dims", "anchors", "mode"})
    ->ArgsProduct({{2, 3}, {4, 8, 16}, {kLosPlain, kLosRobust, kNlosRobust}});

}  // namespace
}  // namespace rtls::core

BENCHMARK_MAIN();
