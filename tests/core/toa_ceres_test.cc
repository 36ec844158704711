// The Ceres reference TOA solver: exact data, noise against the Cramer-Rao bound, robust loss, bad
// input, and agreement with the Eigen fast path (core/toa_solver.h) on random LOS epochs.
#include "core/batch/toa_ceres.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "core/toa_solver.h"

namespace rtls::core {
namespace {

// A 20 x 14 m hall with 6 anchors at 3 m (coplanar) and two at 5 m so 3D is observable.
std::vector<Vec3> HallAnchors() {
  return {{0, 0, 3},  {20, 0, 3},  {20, 14, 3}, {0, 14, 3},
          {10, 0, 5}, {10, 14, 5}, {0, 7, 3},   {20, 7, 3}};
}

std::vector<RangeObservation> Ranges(const std::vector<Vec3>& anchors, const Vec3& p, double sigma,
                                     std::mt19937_64* rng) {
  std::normal_distribution<double> noise(0.0, sigma);
  std::vector<RangeObservation> obs;
  for (const Vec3& a : anchors) {
    obs.push_back({a, (p - a).norm() + (rng != nullptr ? noise(*rng) : 0.0), sigma, false});
  }
  return obs;
}

TEST(ToaCeres, ExactRangesGiveTheTruePositionIn2D) {
  const Vec3 truth(6.5, 4.25, 1.2);
  const auto obs = Ranges(HallAnchors(), truth, 0.05, nullptr);
  const Solution s =
      SolveToaCeres2D(obs.data(), static_cast<int>(obs.size()), 1.2, SolverOptions{});
  ASSERT_TRUE(s.ok()) << SolveStatusName(s.status);
  // Noise-free ranges: the minimum of the cost is the truth itself (up to the solver's tolerance).
  EXPECT_LT((s.pos - truth).norm(), 1e-6);
  EXPECT_DOUBLE_EQ(s.pos.z(), 1.2);
  EXPECT_EQ(s.used, 8);
  EXPECT_LT(s.residual_rms, 1e-6);
  // The 2D covariance leaves z out.
  EXPECT_EQ(s.cov(2, 2), 0.0);
  EXPECT_GT(s.cov(0, 0), 0.0);
}

TEST(ToaCeres, ExactRangesGiveTheTruePositionIn3D) {
  const Vec3 truth(13.0, 9.5, 1.0);
  const auto obs = Ranges(HallAnchors(), truth, 0.05, nullptr);
  const Solution s = SolveToaCeres3D(obs.data(), static_cast<int>(obs.size()), SolverOptions{});
  ASSERT_TRUE(s.ok()) << SolveStatusName(s.status);
  EXPECT_LT((s.pos - truth).norm(), 1e-6);
}

TEST(ToaCeres, CoplanarAnchorsStillSolve3DBelowThePlane) {
  // All anchors at 3 m: the linear 3D start is singular, so the start falls back to 2D plus a z
  // below.
  std::vector<Vec3> anchors = {{0, 0, 3}, {20, 0, 3}, {20, 14, 3}, {0, 14, 3}, {10, 7, 3}};
  const Vec3 truth(4.0, 9.0, 0.8);
  const auto obs = Ranges(anchors, truth, 0.05, nullptr);
  const Solution s = SolveToaCeres3D(obs.data(), static_cast<int>(obs.size()), SolverOptions{});
  ASSERT_TRUE(s.ok()) << SolveStatusName(s.status);
  EXPECT_LT((s.pos - truth).norm(), 1e-5);
}

TEST(ToaCeres, CovarianceMatchesTheScatterOfNoisyFixes) {
  // Over 2000 noisy epochs the empirical covariance of the fixes approaches the CRB
  // (J^T J / sigma^2)^-1 that the solver returns; the trace is compared within 10 %
  // (the sampling error of a variance from 2000 draws is about sqrt(2/2000) = 3 %).
  const Vec3 truth(7.0, 5.0, 1.0);
  std::mt19937_64 rng(42);
  double sx = 0.0, sy = 0.0, sxx = 0.0, syy = 0.0, trace_cov = 0.0;
  const int n = 2000;
  for (int k = 0; k < n; ++k) {
    const auto obs = Ranges(HallAnchors(), truth, 0.05, &rng);
    const Solution s = SolveToaCeres2D(obs.data(), 8, 1.0, SolverOptions{});
    ASSERT_TRUE(s.ok());
    const double ex = s.pos.x() - truth.x(), ey = s.pos.y() - truth.y();
    sx += ex;
    sy += ey;
    sxx += ex * ex;
    syy += ey * ey;
    trace_cov = s.cov(0, 0) + s.cov(1, 1);
  }
  const double var = (sxx + syy) / n - (sx * sx + sy * sy) / (static_cast<double>(n) * n);
  EXPECT_NEAR(var / trace_cov, 1.0, 0.1);
}

TEST(ToaCeres, CauchyLossResistsOneNlosRange) {
  // One range 1.5 m long (30 sigma): least squares is pulled by decimetres, Cauchy at 1.5 sigma
  // hardly moves (the outlier's weight 1/(1 + 30^2/1.5^2) is ~0.25 %).
  const Vec3 truth(5.0, 5.0, 1.0);
  auto obs = Ranges(HallAnchors(), truth, 0.05, nullptr);
  obs[2].range += 1.5;
  SolverOptions plain;
  SolverOptions robust;
  robust.loss = RobustLoss::kCauchy;
  robust.loss_scale = 1.5;
  const Solution ls = SolveToaCeres2D(obs.data(), 8, 1.0, plain);
  const Solution rb = SolveToaCeres2D(obs.data(), 8, 1.0, robust, &truth);
  ASSERT_TRUE(ls.ok());
  ASSERT_TRUE(rb.ok());
  EXPECT_GT((ls.pos - truth).norm(), 0.1);
  EXPECT_LT((rb.pos - truth).norm(), 0.02);
}

TEST(ToaCeres, BadInputIsReportedNotThrown) {
  const auto good = Ranges(HallAnchors(), Vec3(5, 5, 1), 0.05, nullptr);
  auto nan = good;
  nan[1].range = std::nan("");
  EXPECT_EQ(SolveToaCeres2D(nan.data(), 8, 1.0, SolverOptions{}).status,
            SolveStatus::kInvalidInput);
  auto zero_sigma = good;
  zero_sigma[0].sigma = 0.0;
  EXPECT_EQ(SolveToaCeres2D(zero_sigma.data(), 8, 1.0, SolverOptions{}).status,
            SolveStatus::kInvalidInput);
  EXPECT_EQ(SolveToaCeres2D(good.data(), 2, 1.0, SolverOptions{}).status,
            SolveStatus::kTooFewAnchors);
  EXPECT_EQ(SolveToaCeres3D(good.data(), 3, SolverOptions{}).status, SolveStatus::kTooFewAnchors);
  // Three collinear anchors: a 2D fix is ambiguous (mirror image), the linear start is singular.
  std::vector<Vec3> line = {{0, 0, 3}, {10, 0, 3}, {20, 0, 3}};
  const auto col = Ranges(line, Vec3(5, 5, 1), 0.05, nullptr);
  EXPECT_EQ(SolveToaCeres2D(col.data(), 3, 1.0, SolverOptions{}).status,
            SolveStatus::kDegenerateGeometry);
}

TEST(ToaCeres, CoverageMarginRefusesAFixFarOutsideTheAnchors) {
  const Vec3 truth(40.0, 7.0, 1.0);  // 20 m beyond the hall's east wall
  const auto obs = Ranges(HallAnchors(), truth, 0.05, nullptr);
  SolverOptions options;
  options.coverage_margin = 5.0;
  EXPECT_EQ(SolveToaCeres2D(obs.data(), 8, 1.0, options).status, SolveStatus::kOutsideCoverage);
}

TEST(ToaCeres, AgreesWithTheEigenFastPathOnRandomLosEpochs) {
  // The fast path and this reference minimise the same cost; on LOS epochs (sigma 5 cm, tags
  // anywhere in the hall, 4-8 anchors) both must land within 1 mm of each other.
  std::mt19937_64 rng(7);
  std::uniform_real_distribution<double> ux(1.0, 19.0), uy(1.0, 13.0), uz(0.3, 2.0);
  const auto anchors = HallAnchors();
  SolverOptions options;
  options.max_iterations = 20;
  int compared_2d = 0, compared_3d = 0;
  double worst_2d = 0.0, worst_3d = 0.0;
  for (int k = 0; k < 300; ++k) {
    const Vec3 truth(ux(rng), uy(rng), uz(rng));
    auto obs = Ranges(anchors, truth, 0.05, &rng);
    const int n = 4 + k % 5;
    const Solution ref2 = SolveToaCeres2D(obs.data(), n, truth.z(), options);
    const Solution fast2 = SolveToa2D(obs.data(), n, truth.z(), options);
    if (ref2.ok() && fast2.ok()) {
      worst_2d = std::max(worst_2d, (ref2.pos - fast2.pos).norm());
      ++compared_2d;
    }
    if (n >= 6) {  // the two raised anchors are indices 4 and 5
      const Solution ref3 = SolveToaCeres3D(obs.data(), n, options);
      const Solution fast3 = SolveToa3D(obs.data(), n, options);
      if (ref3.ok() && fast3.ok()) {
        worst_3d = std::max(worst_3d, (ref3.pos - fast3.pos).norm());
        ++compared_3d;
      }
    }
  }
  std::printf("fast path vs Ceres: %d 2D epochs, worst %.2e m; %d 3D epochs, worst %.2e m\n",
              compared_2d, worst_2d, compared_3d, worst_3d);
  EXPECT_GT(compared_2d, 290);
  EXPECT_GT(compared_3d, 150);
  EXPECT_LT(worst_2d, 1e-3);
  EXPECT_LT(worst_3d, 1e-3);
}

}  // namespace
}  // namespace rtls::core
