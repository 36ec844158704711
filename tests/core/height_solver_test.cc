// The height solver (anchors all at one height): its height against the Cramer-Rao bound, the
// mirror image it must not take, its inputs, and its outlier rejection. Seeded Monte Carlo.
#include "core/height_solver.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

namespace rtls::core {
namespace {

constexpr double kSigma = 0.05;

// 6 anchors under a 4 m ceiling around a 20 x 14 m hall.
std::vector<Vec3> Ceiling(double z = 4.0) {
  return {{0, 0, z}, {10, 0, z}, {20, 0, z}, {20, 14, z}, {10, 14, z}, {0, 14, z}};
}

std::vector<RangeObservation> Ranges(const std::vector<Vec3>& anchors, const Vec3& p,
                                     std::mt19937_64* rng, double sigma = kSigma) {
  std::normal_distribution<double> noise(0.0, sigma);
  std::vector<RangeObservation> obs;
  for (const Vec3& a : anchors) {
    obs.push_back(RangeObservation{a, (p - a).norm() + noise(*rng), sigma, false});
  }
  return obs;
}

TEST(HeightSolver, AnchorsAtOneHeightNeedFourNotCollinearAtAboutOneHeight) {
  std::vector<Vec3> a = Ceiling();
  EXPECT_TRUE(AnchorsAtOneHeight(a.data(), 6, 0.5));
  EXPECT_FALSE(AnchorsAtOneHeight(a.data(), 3, 0.5));  // three: no redundancy for the height
  a[1].z() = 3.0;                                      // one anchor a metre lower
  EXPECT_FALSE(AnchorsAtOneHeight(a.data(), 6, 0.5));
  const std::vector<Vec3> line = {{0, 0, 4}, {5, 0, 4}, {10, 0, 4}, {15, 0, 4}};
  EXPECT_FALSE(AnchorsAtOneHeight(line.data(), 4, 0.5));
  double plane = 0.0;
  const std::vector<Vec3> tilted = {{0, 0, 3.9}, {10, 0, 4.1}, {10, 10, 4.0}, {0, 10, 4.0}};
  ASSERT_TRUE(AnchorsAtOneHeight(tilted.data(), 4, 0.5, &plane));
  EXPECT_NEAR(plane, 4.0, 1e-12);  // the mean height
}

// Without noise the solution is the tag, below the ceiling, for heights 0.1-2.1 m; its mirror
// image 2 * 4 - z fits the ranges as well and must not come out.
TEST(HeightSolver, FindsTheTagBelowTheCeilingNotItsMirrorImage) {
  const std::vector<Vec3> anchors = Ceiling();
  for (double z = 0.1; z <= 2.15; z += 0.5) {
    for (const Vec2& xy : {Vec2(3, 4), Vec2(10, 7), Vec2(17, 12)}) {
      const Vec3 p(xy.x(), xy.y(), z);
      std::vector<RangeObservation> obs;
      for (const Vec3& a : anchors) obs.push_back(RangeObservation{a, (p - a).norm(), kSigma});
      const Solution s = SolveToaHeight(obs.data(), 6, SolverOptions(), HeightSolverOptions());
      ASSERT_TRUE(s.ok()) << SolveStatusName(s.status);
      EXPECT_NEAR((s.pos - p).norm(), 0.0, 1e-4) << z;
      EXPECT_GT(s.cov(2, 2), s.cov(0, 0));  // the height is the less certain direction
    }
  }
  // The other side when the site says so: anchors on the floor, tags above.
  const std::vector<Vec3> floor = Ceiling(0.0);
  const Vec3 p(6, 5, 1.5);
  std::vector<RangeObservation> obs;
  for (const Vec3& a : floor) obs.push_back(RangeObservation{a, (p - a).norm(), kSigma});
  HeightSolverOptions above;
  above.tags_above = true;
  const Solution s = SolveToaHeight(obs.data(), 6, SolverOptions(), above);
  ASSERT_TRUE(s.ok());
  EXPECT_NEAR((s.pos - p).norm(), 0.0, 1e-4);
}

TEST(HeightSolver, RefusesTooFewAnchorsCollinearAnchorsAndBadInput) {
  std::vector<RangeObservation> obs;
  for (const Vec3& a : Ceiling()) obs.push_back(RangeObservation{a, 8.0, kSigma});
  EXPECT_EQ(SolveToaHeight(obs.data(), 3, SolverOptions(), {}).status, SolveStatus::kTooFewAnchors);
  std::vector<RangeObservation> line = obs;
  for (int i = 0; i < 4; ++i) line[static_cast<size_t>(i)].anchor = Vec3(5.0 * i, 0, 4);
  EXPECT_EQ(SolveToaHeight(line.data(), 4, SolverOptions(), {}).status,
            SolveStatus::kDegenerateGeometry);
  obs[2].range = std::nan("");
  EXPECT_EQ(SolveToaHeight(obs.data(), 6, SolverOptions(), {}).status, SolveStatus::kInvalidInput);
}

// Monte Carlo: the height's RMSE over 2000 fixes at each of several points is within 1.2x its
// Cramer-Rao bound (HeightCrb), with 4 and with 6 ceiling anchors, no prior.
TEST(HeightSolver, HeightBelowCoplanarAnchorsIsWithinItsCramerRaoBound) {
  std::mt19937_64 rng(13);
  for (const int n_anchors : {4, 6}) {
    std::vector<Vec3> anchors = Ceiling();
    if (n_anchors == 4) anchors = {anchors[0], anchors[2], anchors[3], anchors[5]};
    for (const Vec3& p : {Vec3(5, 4, 0.1), Vec3(10, 7, 1.0), Vec3(14, 9, 2.1), Vec3(3, 11, 0.6)}) {
      const double crb = HeightCrb(anchors.data(), n_anchors, p, kSigma);
      double sum_sq = 0.0, sum = 0.0;
      int n = 0, failed = 0;
      for (int k = 0; k < 2000; ++k) {
        const auto obs = Ranges(anchors, p, &rng);
        const Solution s = SolveToaHeight(obs.data(), n_anchors, SolverOptions(), {});
        if (!s.ok()) {
          ++failed;
          continue;
        }
        const double e = s.pos.z() - p.z();
        sum_sq += e * e;
        sum += e;
        ++n;
      }
      const double rmse = std::sqrt(sum_sq / n);
      std::printf(
          "%d anchors, tag (%.0f, %.0f, %.1f): height RMSE %.4f m, CRB %.4f m (%.3fx), "
          "bias %+.4f m, %d failed\n",
          n_anchors, p.x(), p.y(), p.z(), rmse, crb, rmse / crb, sum / n, failed);
      EXPECT_EQ(failed, 0);
      EXPECT_LT(rmse, 1.2 * crb);
    }
  }
}

// With 6 anchors and one range 2 m long (NLOS), the robust path drops that anchor.
TEST(HeightSolver, DropsOneLongRangeWhenTheAllAnchorFitFails) {
  std::mt19937_64 rng(7);
  const std::vector<Vec3> anchors = Ceiling();
  const Vec3 p(8, 6, 1.2);
  SolverOptions options;
  options.rejection = OutlierRejection::kAuto;
  int dropped_right = 0;
  double sum_sq = 0.0;
  for (int k = 0; k < 200; ++k) {
    auto obs = Ranges(anchors, p, &rng);
    obs[3].range += 2.0;
    const Solution s = SolveToaHeight(obs.data(), 6, options, {});
    ASSERT_TRUE(s.ok());
    if (s.rejected == (1u << 3)) ++dropped_right;
    sum_sq += (s.pos - p).squaredNorm();
  }
  EXPECT_GE(dropped_right, 195);
  EXPECT_LT(std::sqrt(sum_sq / 200), 0.3);
}

// The prior holds the height where the ranges cannot tell it: a tag in the anchors' plane.
TEST(HeightSolver, APriorKeepsTheHeightWhereTheRangesCannotTellIt) {
  std::mt19937_64 rng(3);
  const std::vector<Vec3> anchors = Ceiling(1.0);
  const Vec3 p(9, 6, 1.0);
  HeightSolverOptions ho;
  ho.prior_z = 1.0;
  ho.prior_sigma = 1.0;
  double xy_sq = 0.0;
  for (int k = 0; k < 200; ++k) {
    const auto obs = Ranges(anchors, p, &rng);
    const Solution s = SolveToaHeight(obs.data(), 6, SolverOptions(), ho);
    ASSERT_TRUE(s.ok()) << SolveStatusName(s.status);
    EXPECT_LT(s.pos.z(), 1.0);                      // still on the tags' side
    EXPECT_LE(std::sqrt(s.cov(2, 2)), 1.0 + 1e-9);  // no worse than the prior
    xy_sq += (s.pos - p).head<2>().squaredNorm();
  }
  EXPECT_LT(std::sqrt(xy_sq / 200), 0.1);  // x, y are fine: the height barely moves the ranges
}

}  // namespace
}  // namespace rtls::core
