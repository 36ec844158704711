// Monte Carlo of the TOA solver against the Cramer-Rao bound, LOS and with NLOS links.
// Fixed seeds; each case runs 4000 fixes in a few milliseconds.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "core/bounds.h"
#include "core/toa_solver.h"

namespace rtls::core {
namespace {

constexpr int kFixes = 4000;
constexpr double kSigma = 0.05;

// 8 anchors around a 24 x 18 m hall. In 3D the corners are high and the edge middles low.
std::vector<Vec3> Hall(bool three_d) {
  const double hi = 3.5, lo = three_d ? 0.4 : 3.5;
  return {{0, 0, hi},   {12, 0, lo},  {24, 0, hi}, {24, 9, lo},
          {24, 18, hi}, {12, 18, lo}, {0, 18, hi}, {0, 9, lo}};
}

struct Outcome {
  double rmse = 0.0;       // sqrt(mean |error|^2), m (horizontal in 2D, full in 3D)
  double bound = 0.0;      // sqrt(mean trace(CRB)) over the same points, m
  double within_05 = 0.0;  // share of fixes with error <= 0.5 m
  int failed = 0;          // fixes without status kOk
};

// Tag points uniform over the hall's inner part (1 m from the walls), z in [0.5, 2.5] in 3D.
// NLOS: `nlos_links` of the 8 links of every fix, chosen at random, get a bias; or, with
// nlos_links < 0, each link independently with probability `nlos_share`.
Outcome Simulate(bool three_d, double nlos_share, const SolverOptions& options, std::uint64_t seed,
                 int nlos_links = -1) {
  const std::vector<Vec3> anchors = Hall(three_d);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> ux(1.0, 23.0), uy(1.0, 17.0), uz(0.5, 2.5), u01(0, 1);
  std::uniform_real_distribution<double> bias(0.3, 2.0);
  std::normal_distribution<double> noise(0.0, kSigma);
  BoundOptions bo;
  bo.sigma = kSigma;
  bo.three_d = three_d;
  double se = 0.0, strace = 0.0;
  int within = 0;
  Outcome out;
  std::vector<RangeObservation> obs(anchors.size());
  std::uniform_int_distribution<int> pick(0, static_cast<int>(anchors.size()) - 1);
  for (int k = 0; k < kFixes; ++k) {
    const Vec3 p(ux(rng), uy(rng), three_d ? uz(rng) : 1.0);
    for (size_t i = 0; i < anchors.size(); ++i) {
      obs[i].anchor = anchors[i];
      obs[i].sigma = kSigma;
      obs[i].range = (p - anchors[i]).norm() + noise(rng);
      if (nlos_links < 0 && u01(rng) < nlos_share) obs[i].range += bias(rng);
    }
    for (std::uint32_t chosen = 0; __builtin_popcount(chosen) < std::max(0, nlos_links);) {
      const int i = pick(rng);
      if (chosen >> i & 1u) continue;
      chosen |= 1u << i;
      obs[static_cast<size_t>(i)].range += bias(rng);
    }
    const int n = static_cast<int>(obs.size());
    const Solution s =
        three_d ? SolveToa3D(obs.data(), n, options) : SolveToa2D(obs.data(), n, p.z(), options);
    if (!s.ok()) {
      ++out.failed;
      continue;
    }
    const double e2 = three_d ? (s.pos - p).squaredNorm() : (s.pos - p).head<2>().squaredNorm();
    se += e2;
    if (e2 <= 0.25) ++within;
    const PointBound b = CramerRaoBound(anchors.data(), n, p, bo);
    strace += b.cov.trace();
  }
  const int ok = kFixes - out.failed;
  out.rmse = std::sqrt(se / ok);
  out.bound = std::sqrt(strace / ok);
  out.within_05 = static_cast<double>(within) / kFixes;
  return out;
}

TEST(ToaMonteCarlo, LosRmseIsWithinFivePercentOfTheBoundIn2D) {
  const Outcome o = Simulate(false, 0.0, SolverOptions{}, 20261213);
  std::printf("2D LOS: RMSE %.4f m, CRB %.4f m, ratio %.3f\n", o.rmse, o.bound, o.rmse / o.bound);
  EXPECT_EQ(o.failed, 0);
  // Gauss-Newton is efficient at 5 cm on 10-25 m ranges; 4000 fixes estimate the RMSE to ~1 %.
  EXPECT_NEAR(o.rmse / o.bound, 1.0, 0.05);
}

TEST(ToaMonteCarlo, LosRmseIsWithinFivePercentOfTheBoundIn3D) {
  const Outcome o = Simulate(true, 0.0, SolverOptions{}, 20261214);
  std::printf("3D LOS: RMSE %.4f m, CRB %.4f m, ratio %.3f\n", o.rmse, o.bound, o.rmse / o.bound);
  EXPECT_EQ(o.failed, 0);
  EXPECT_NEAR(o.rmse / o.bound, 1.0, 0.05);
}

TEST(ToaMonteCarlo, RejectionOnCostsNothingInLineOfSight) {
  // Evidence first (core/robust_estimator.h): in LOS only the ~1 % of epochs whose all-anchor fit
  // fails the test at the 1 % false-alarm rate are searched, so the same epochs solved with
  // rejection on and off have the same RMSE to within a percent.
  SolverOptions robust;
  robust.rejection = OutlierRejection::kAuto;
  for (const bool three_d : {false, true}) {
    const Outcome on = Simulate(three_d, 0.0, robust, 20261218);
    const Outcome off = Simulate(three_d, 0.0, SolverOptions{}, 20261218);
    std::printf("%s LOS rejection auto: RMSE %.4f m, CRB %.4f m, ratio %.4f (off %.4f)\n",
                three_d ? "3D" : "2D", on.rmse, on.bound, on.rmse / on.bound, off.rmse / off.bound);
    EXPECT_EQ(on.failed, 0);
    // Seen: 2D 1.0084 (off 1.0008; 1.0082 before the shared estimator), 3D 0.9966 (off 0.9921).
    EXPECT_LE(on.rmse / off.rmse, 1.01);
    EXPECT_LE(on.rmse / on.bound, 1.03);  // 4000 fixes: ~1.1 % Monte Carlo error
  }
}

TEST(ToaMonteCarlo, RobustPathKeepsNlosFixesNearTheLosBound) {
  // 25 % of links NLOS (+0.3..2 m): 2 of the 8 links of every fix, so that 6 LOS anchors stay in
  // view. The bound is the LOS one of all 8 anchors.
  SolverOptions robust;
  robust.rejection = OutlierRejection::kAuto;
  const Outcome o = Simulate(false, 0.0, robust, 20261215, 2);
  std::printf("2D 2 of 8 NLOS robust: RMSE %.4f m, LOS CRB %.4f m, ratio %.3f, within 0.5 m %.4f\n",
              o.rmse, o.bound, o.rmse / o.bound, o.within_05);
  const Outcome plain = Simulate(false, 0.0, SolverOptions{}, 20261215, 2);
  std::printf("2D 2 of 8 NLOS plain:  RMSE %.4f m, within 0.5 m %.4f\n", plain.rmse,
              plain.within_05);
  EXPECT_EQ(o.failed, 0);
  // Dropping the 2 NLOS links leaves 6 of 8 anchors: the bound grows by ~sqrt(8/6) = 1.15.
  // Reached 1.213 and 100 % with this seed (1.5 / 0.99 before the fallback fix).
  EXPECT_LT(o.rmse, 1.25 * o.bound);
  EXPECT_GE(o.within_05, 0.999);
}

TEST(ToaMonteCarlo, IndependentNlosLinksAreReported) {
  // Each link NLOS with probability 0.25: 3 % of fixes have 5 or more NLOS links of 8, more than
  // the solver may drop (it keeps dims + 2 = 4), so only a loose check; the figures are printed.
  SolverOptions robust;
  robust.rejection = OutlierRejection::kAuto;
  const Outcome o = Simulate(false, 0.25, robust, 20261216);
  std::printf("2D Bernoulli 25%% NLOS robust: RMSE %.4f m, ratio %.3f, within 0.5 m %.4f\n", o.rmse,
              o.rmse / o.bound, o.within_05);
  EXPECT_GE(o.within_05, 0.975);  // 0.984 with this seed
}

TEST(ToaMonteCarlo, RobustPathIn3DLosesMoreToNlos) {
  SolverOptions robust;
  robust.rejection = OutlierRejection::kAuto;
  const Outcome o = Simulate(true, 0.0, robust, 20261217, 2);
  std::printf("3D 2 of 8 NLOS robust: RMSE %.4f m, LOS CRB %.4f m, ratio %.3f, within 0.5 m %.4f\n",
              o.rmse, o.bound, o.rmse / o.bound, o.within_05);
  // Height is the weak direction here (CRB ~0.12 m of 3D error): a bias on a low anchor moves z
  // while the residuals stay consistent, so 3D keeps a looser check than 2D.
  EXPECT_GE(o.within_05, 0.965);     // 0.974 with this seed
  EXPECT_LT(o.rmse, 1.8 * o.bound);  // 1.727 with this seed (2.5 before the fallback fix)
}

}  // namespace
}  // namespace rtls::core
