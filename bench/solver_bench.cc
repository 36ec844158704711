// Fixes per second of the single-epoch TOA solver: linear start only, Gauss-Newton, and the robust
// path on LOS input and on input with 25 % NLOS links, in 2D and 3D, with 4, 8 and 16 anchors.
// Inputs are generated (seeded) before the timed loop; items/s is fixes per second on one core;
// rmse_m is the horizontal RMSE of the ok fixes against the generated truth.
#include <benchmark/benchmark.h>

#include <cmath>
#include <random>
#include <vector>

#include "core/toa_solver.h"

namespace rtls::core {
namespace {

constexpr int kEpochs = 1024;
constexpr double kSigma = 0.05;

enum Mode { kLinear, kGaussNewton, kRobustLos, kRobustNlos };

struct Input {
  int n = 0;
  std::vector<RangeObservation> obs;  // kEpochs * n
  std::vector<double> height;
  std::vector<Vec3> truth;
};

// n anchors on a 30 x 20 m rectangle's perimeter; in 3D alternately at 3.5 and 0.4 m.
std::vector<Vec3> Anchors(int n, bool three_d) {
  std::vector<Vec3> a;
  for (int k = 0; k < n; ++k) {
    const double t = 2.0 * M_PI * (k + 0.5) / n;
    const double x = 15.0 + 15.0 * std::cos(t), y = 10.0 + 10.0 * std::sin(t);
    a.push_back(Vec3(x, y, three_d && k % 2 == 1 ? 0.4 : 3.5));
  }
  return a;
}

Input Make(int n, bool three_d, double nlos_share) {
  Input in;
  in.n = n;
  const std::vector<Vec3> anchors = Anchors(n, three_d);
  std::mt19937_64 rng(42 + static_cast<unsigned>(n) + (three_d ? 100u : 0u));
  std::uniform_real_distribution<double> ux(3, 27), uy(3, 17), uz(0.5, 2.5), u01(0, 1),
      bias(0.3, 2.0);
  std::normal_distribution<double> noise(0, kSigma);
  for (int e = 0; e < kEpochs; ++e) {
    const Vec3 p(ux(rng), uy(rng), three_d ? uz(rng) : 1.0);
    in.height.push_back(p.z());
    in.truth.push_back(p);
    for (const Vec3& a : anchors) {
      RangeObservation o;
      o.anchor = a;
      o.sigma = kSigma;
      o.range = (p - a).norm() + noise(rng);
      if (u01(rng) < nlos_share) o.range += bias(rng);
      in.obs.push_back(o);
    }
  }
  return in;
}

void BM_Toa(benchmark::State& state, bool three_d, Mode mode) {
  const int n = static_cast<int>(state.range(0));
  const Input in = Make(n, three_d, mode == kRobustNlos ? 0.25 : 0.0);
  SolverOptions options;
  if (mode == kRobustLos || mode == kRobustNlos) options.rejection = OutlierRejection::kAuto;
  int e = 0;
  int failed = 0;
  double se = 0.0;  // squared horizontal error of the ok fixes
  long ok = 0;
  for (auto _ : state) {
    const RangeObservation* obs = in.obs.data() + static_cast<size_t>(e) * static_cast<size_t>(n);
    Solution s;
    if (mode == kLinear) {
      s = three_d ? SolveToaLinear3D(obs, n)
                  : SolveToaLinear2D(obs, n, in.height[static_cast<size_t>(e)]);
    } else {
      s = three_d ? SolveToa3D(obs, n, options)
                  : SolveToa2D(obs, n, in.height[static_cast<size_t>(e)], options);
    }
    failed += s.ok() ? 0 : 1;
    if (s.ok()) {
      se += (s.pos - in.truth[static_cast<size_t>(e)]).head<2>().squaredNorm();
      ++ok;
    }
    benchmark::DoNotOptimize(s);
    if (++e == kEpochs) e = 0;
  }
  state.SetItemsProcessed(static_cast<int64_t>(state.iterations()));
  // Horizontal RMSE of the ok fixes (m): a faster robust path must not buy its speed with accuracy.
  state.counters["rmse_m"] =
      benchmark::Counter(ok > 0 ? std::sqrt(se / static_cast<double>(ok)) : 0.0);
  state.counters["failed_share"] =
      benchmark::Counter(static_cast<double>(failed) / static_cast<double>(state.iterations()));
}

BENCHMARK_CAPTURE(BM_Toa, linear_2d, false, kLinear)->Arg(4)->Arg(8)->Arg(16);
BENCHMARK_CAPTURE(BM_Toa, gauss_newton_2d, false, kGaussNewton)->Arg(4)->Arg(8)->Arg(16);
BENCHMARK_CAPTURE(BM_Toa, robust_los_2d, false, kRobustLos)->Arg(4)->Arg(8)->Arg(16);
BENCHMARK_CAPTURE(BM_Toa, robust_nlos25_2d, false, kRobustNlos)->Arg(4)->Arg(8)->Arg(16);
BENCHMARK_CAPTURE(BM_Toa, linear_3d, true, kLinear)->Arg(4)->Arg(8)->Arg(16);
BENCHMARK_CAPTURE(BM_Toa, gauss_newton_3d, true, kGaussNewton)->Arg(4)->Arg(8)->Arg(16);
BENCHMARK_CAPTURE(BM_Toa, robust_los_3d, true, kRobustLos)->Arg(4)->Arg(8)->Arg(16);
BENCHMARK_CAPTURE(BM_Toa, robust_nlos25_3d, true, kRobustNlos)->Arg(4)->Arg(8)->Arg(16);

}  // namespace
}  // namespace rtls::core

BENCHMARK_MAIN();
