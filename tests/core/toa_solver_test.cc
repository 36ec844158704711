#include "core/toa_solver.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "core/bounds.h"

namespace rtls::core {
namespace {

// 8 anchors on the edges of a 20 x 20 m room at 3 m (2D cases).
std::vector<Vec3> Room2D() {
  return {{0, 0, 3},   {10, 0, 3},  {20, 0, 3}, {20, 10, 3},
          {20, 20, 3}, {10, 20, 3}, {0, 20, 3}, {0, 10, 3}};
}

// 8 anchors at two heights (3D cases): corners high, edge middles low.
std::vector<Vec3> Room3D() {
  return {{0, 0, 3.5},   {10, 0, 0.3},  {20, 0, 3.5}, {20, 10, 0.3},
          {20, 20, 3.5}, {10, 20, 0.3}, {0, 20, 3.5}, {0, 10, 0.3}};
}

std::vector<RangeObservation> Exact(const std::vector<Vec3>& anchors, const Vec3& p,
                                    double sigma = 0.05) {
  std::vector<RangeObservation> obs;
  for (const Vec3& a : anchors) {
    RangeObservation o;
    o.anchor = a;
    o.range = (p - a).norm();
    o.sigma = sigma;
    obs.push_back(o);
  }
  return obs;
}

std::vector<RangeObservation> Noisy(const std::vector<Vec3>& anchors, const Vec3& p, double sigma,
                                    std::mt19937_64* rng) {
  std::normal_distribution<double> noise(0.0, sigma);
  std::vector<RangeObservation> obs = Exact(anchors, p, sigma);
  for (RangeObservation& o : obs) o.range += noise(*rng);
  return obs;
}

int N(const std::vector<RangeObservation>& obs) { return static_cast<int>(obs.size()); }

TEST(ToaResidual, JacobianMatchesCentralDifferences) {
  RangeObservation o;
  o.anchor = Vec3(1.0, -2.0, 3.0);
  o.range = 7.5;
  for (const Vec3& p : {Vec3(4, 5, 1), Vec3(-3, 0.5, 2.9), Vec3(1.1, -2, -4)}) {
    Vec3 j;
    const double r = ToaResidual(o, p, &j);
    EXPECT_NEAR(r, 7.5 - (p - o.anchor).norm(), 1e-12);
    for (int k = 0; k < 3; ++k) {
      // Central difference with h = 1e-6 m: truncation ~h^2 / |p - a| ~ 1e-13, rounding ~1e-10.
      const double h = 1e-6;
      Vec3 hi = p, lo = p;
      hi(k) += h;
      lo(k) -= h;
      const double numeric = (ToaResidual(o, hi) - ToaResidual(o, lo)) / (2.0 * h);
      EXPECT_NEAR(j(k), numeric, 1e-8) << "component " << k;
    }
  }
}

TEST(SolveToa2D, RecoversANoiseFreePositionAndItsCramerRaoCovariance) {
  const std::vector<Vec3> anchors = Room2D();
  const Vec3 truth(6.3, 12.9, 1.0);
  const auto obs = Exact(anchors, truth);
  const Solution s = SolveToa2D(obs.data(), N(obs), 1.0, SolverOptions{});
  ASSERT_EQ(s.status, SolveStatus::kOk);
  EXPECT_LT((s.pos - truth).norm(), 1e-6);
  EXPECT_EQ(s.pos.z(), 1.0);
  EXPECT_EQ(s.used, 8);
  EXPECT_EQ(s.rejected, 0u);
  EXPECT_LE(s.iterations, 4);  // linear start + quadratic convergence
  // (J^T W J)^-1 at the truth is the TOA Cramer-Rao bound for sigma 0.05.
  BoundOptions bo;
  bo.sigma = 0.05;
  const PointBound b = CramerRaoBound(anchors.data(), 8, truth, bo);
  ASSERT_TRUE(b.ok);
  EXPECT_NEAR((s.cov - b.cov).norm(), 0.0, 1e-9);
  EXPECT_EQ(s.cov(2, 2), 0.0);
}

TEST(SolveToa3D, RecoversANoiseFreePositionWithAnchorsAtTwoHeights) {
  const std::vector<Vec3> anchors = Room3D();
  const Vec3 truth(14.0, 4.5, 1.7);
  const auto obs = Exact(anchors, truth);
  const Solution s = SolveToa3D(obs.data(), N(obs), SolverOptions{});
  ASSERT_EQ(s.status, SolveStatus::kOk);
  EXPECT_LT((s.pos - truth).norm(), 1e-6);
  EXPECT_GT(s.cov(2, 2), 0.0);
}

TEST(SolveToaLinear, IsExactWithoutNoise) {
  const Vec3 truth(6.3, 12.9, 1.0);
  const auto obs2 = Exact(Room2D(), truth);
  const Solution l2 = SolveToaLinear2D(obs2.data(), N(obs2), 1.0);
  ASSERT_TRUE(l2.ok());
  EXPECT_LT((l2.pos - truth).norm(), 1e-8);
  const auto obs3 = Exact(Room3D(), truth);
  const Solution l3 = SolveToaLinear3D(obs3.data(), N(obs3));
  ASSERT_TRUE(l3.ok());
  EXPECT_LT((l3.pos - truth).norm(), 1e-8);
}

TEST(SolveToa2D, BadInputsGiveAStatusNeverNaN) {
  const auto good = Exact(Room2D(), Vec3(5, 5, 1));
  auto nan = good;
  nan[3].range = std::nan("");
  EXPECT_EQ(SolveToa2D(nan.data(), 8, 1.0, SolverOptions{}).status, SolveStatus::kInvalidInput);
  auto zero_sigma = good;
  zero_sigma[0].sigma = 0.0;
  EXPECT_EQ(SolveToa2D(zero_sigma.data(), 8, 1.0, SolverOptions{}).status,
            SolveStatus::kInvalidInput);
  auto bad_anchor = good;
  bad_anchor[1].anchor.x() = INFINITY;
  EXPECT_EQ(SolveToa3D(bad_anchor.data(), 8, SolverOptions{}).status, SolveStatus::kInvalidInput);
  EXPECT_EQ(SolveToa2D(good.data(), 8, std::nan(""), SolverOptions{}).status,
            SolveStatus::kInvalidInput);
  EXPECT_EQ(SolveToa2D(nullptr, 0, 1.0, SolverOptions{}).status, SolveStatus::kInvalidInput);
  std::vector<RangeObservation> many(kMaxAnchorsPerEpoch + 1, good[0]);
  EXPECT_EQ(SolveToa2D(many.data(), N(many), 1.0, SolverOptions{}).status,
            SolveStatus::kInvalidInput);
  // Two anchors in 2D (two mirror solutions), three in 3D: too few.
  EXPECT_EQ(SolveToa2D(good.data(), 2, 1.0, SolverOptions{}).status, SolveStatus::kTooFewAnchors);
  EXPECT_EQ(SolveToa3D(good.data(), 3, SolverOptions{}).status, SolveStatus::kTooFewAnchors);
  const Vec3 init(std::nan(""), 0, 0);
  const Solution s = SolveToa2D(good.data(), 8, 1.0, SolverOptions{}, &init);
  EXPECT_EQ(s.status, SolveStatus::kInvalidInput);
  EXPECT_TRUE(s.pos.allFinite());
}

TEST(SolveToa2D, CollinearAnchorsAreDegenerate) {
  // Four anchors on y = 0: the tag and its mirror in that line fit equally well.
  const std::vector<Vec3> line = {{0, 0, 3}, {5, 0, 3}, {12, 0, 3}, {20, 0, 3}};
  const auto obs = Exact(line, Vec3(8, 6, 1));
  const Solution s = SolveToa2D(obs.data(), N(obs), 1.0, SolverOptions{});
  EXPECT_EQ(s.status, SolveStatus::kDegenerateGeometry);
  EXPECT_TRUE(s.pos.allFinite());
  EXPECT_TRUE(s.cov.allFinite());
}

TEST(SolveToa3D, CoplanarCeilingAnchorsAreDegenerateInHeight) {
  // Every anchor at 3 m: the warehouse case the Engine solves in 2D instead.
  const auto obs = Exact(Room2D(), Vec3(8, 6, 1));
  const Solution s = SolveToa3D(obs.data(), N(obs), SolverOptions{});
  EXPECT_EQ(s.status, SolveStatus::kDegenerateGeometry);
  EXPECT_TRUE(s.pos.allFinite());
  // The same anchors solve in 2D at the tag height.
  EXPECT_TRUE(SolveToa2D(obs.data(), N(obs), 1.0, SolverOptions{}).ok());
}

TEST(SolveToa2D, TagFarOutsideTheHullIsReportedWhenAMarginIsSet) {
  // 100 m east of a 20 m room: converges (noise-free) but is outside coverage.
  const Vec3 truth(120, 10, 1);
  const auto obs = Exact(Room2D(), truth);
  const Solution plain = SolveToa2D(obs.data(), N(obs), 1.0, SolverOptions{});
  EXPECT_TRUE(plain.ok());
  EXPECT_LT((plain.pos - truth).norm(), 1e-3);
  SolverOptions o;
  o.coverage_margin = 5.0;
  EXPECT_EQ(SolveToa2D(obs.data(), N(obs), 1.0, o).status, SolveStatus::kOutsideCoverage);
  // Inside the room the margin changes nothing.
  const auto inside = Exact(Room2D(), Vec3(3, 17, 1));
  EXPECT_TRUE(SolveToa2D(inside.data(), N(inside), 1.0, o).ok());
}

TEST(SolveToa3D, StartedAboveTheAnchorsStillFindsTheTagBelowThem) {
  // Anchors spread little in height (3.0-3.8 m over 20 m, passing the coplanarity test): a start
  // at the tag's reflection above them (z ~ 5.8) converges there first; the mirror retry brings
  // the solution back below (z 1.2).
  const std::vector<Vec3> anchors = {{0, 0, 3.0},   {10, 0, 3.8},  {20, 0, 3.0}, {20, 10, 3.8},
                                     {20, 20, 3.0}, {10, 20, 3.8}, {0, 20, 3.0}, {0, 10, 3.8}};
  const Vec3 truth(7, 9, 1.2);
  const auto obs = Exact(anchors, truth);
  const Vec3 above(7, 9, 5.8);
  const Solution s = SolveToa3D(obs.data(), N(obs), SolverOptions{}, &above);
  ASSERT_EQ(s.status, SolveStatus::kOk);
  EXPECT_LT((s.pos - truth).norm(), 1e-4);
  // And from the linear start, with noise. The height is weakly determined by these anchors, so a
  // fix may take more than the default 10 iterations (1 of these 50 does: kNotConverged); every
  // one ends below the anchors.
  std::mt19937_64 rng(7);
  int below = 0, ok = 0;
  for (int k = 0; k < 50; ++k) {
    const auto noisy = Noisy(anchors, truth, 0.05, &rng);
    const Solution t = SolveToa3D(noisy.data(), N(noisy), SolverOptions{});
    ok += t.ok() ? 1 : 0;
    if (t.pos.z() < 3.0 && t.pos.z() > 0.0) ++below;
  }
  EXPECT_EQ(below, 50);
  EXPECT_GE(ok, 48);
}

TEST(SolveToa2D, EnumerationDropsTheNlosRange) {
  const Vec3 truth(6.3, 12.9, 1.0);
  auto obs = Exact(Room2D(), truth);
  obs[2].range += 1.5;  // NLOS: 1.5 m longer
  const Solution plain = SolveToa2D(obs.data(), N(obs), 1.0, SolverOptions{});
  EXPECT_GT((plain.pos - truth).norm(), 0.1);  // biased by a decimetre or more
  for (OutlierRejection r :
       {OutlierRejection::kEnumerate, OutlierRejection::kRansac, OutlierRejection::kAuto}) {
    SolverOptions o;
    o.rejection = r;
    const Solution s = SolveToa2D(obs.data(), N(obs), 1.0, o);
    ASSERT_TRUE(s.ok());
    EXPECT_EQ(s.rejected, 1u << 2) << static_cast<int>(r);
    EXPECT_EQ(s.used, 7);
    EXPECT_LT((s.pos - truth).norm(), 1e-6);
  }
}

// The enumeration screens subsets by their linear start before refining them: with three of eight
// ranges long by 0.2-0.4 m (4-8 sigma, partly absorbed by a fit that keeps them) it must still drop
// only long ranges, the longest first, and stay near the truth at every noise draw. (It stops at
// the first drop count with a consistent subset, so a 0.2 m range that the fit absorbs may stay:
// about half of the draws drop all three, as the unscreened enumeration did on the same draws.)
TEST(SolveToa2D, EnumerationDropsThreeModestNlosRangesOfEight) {
  const Vec3 truth(6.3, 12.9, 1.0);
  std::mt19937_64 rng(11);
  int only_long = 0;
  int all_three = 0;
  int found_8_sigma = 0;
  const int trials = 200;
  const std::uint32_t longs = (1u << 1) | (1u << 4) | (1u << 6);
  for (int t = 0; t < trials; ++t) {
    auto obs = Noisy(Room2D(), truth, 0.05, &rng);
    obs[1].range += 0.2;
    obs[4].range += 0.3;
    obs[6].range += 0.4;
    SolverOptions o;
    o.rejection = OutlierRejection::kEnumerate;
    const Solution s = SolveToa2D(obs.data(), N(obs), 1.0, o);
    ASSERT_TRUE(s.ok());
    only_long += (s.rejected & ~longs) == 0 ? 1 : 0;
    all_three += s.rejected == longs ? 1 : 0;
    // 8 sigma: found in all but a rare trial (seen: 199 of 200 since the shared estimator's
    // evidence rule, which keeps an observation whose drop does not remove a gate^2 of chi^2).
    found_8_sigma += (s.rejected & (1u << 6)) != 0 ? 1 : 0;
    // With five of eight anchors left the error stays within a few sigma of the bound (~5 cm).
    EXPECT_LT((s.pos - truth).norm(), 0.25) << t;
  }
  EXPECT_GT(only_long, trials * 9 / 10);
  EXPECT_GT(all_three, trials / 4);
  EXPECT_GE(found_8_sigma, trials - 2);
}

TEST(SolveToa2D, RansacDropsSeveralNlosRangesAmongSixteen) {
  std::vector<Vec3> anchors;
  for (int k = 0; k < 16; ++k) {
    const double t = 2.0 * M_PI * k / 16.0;
    anchors.push_back(Vec3(10 + 10 * std::cos(t), 10 + 10 * std::sin(t), 3.0));
  }
  const Vec3 truth(12, 7, 1);
  std::mt19937_64 rng(3);
  auto obs = Noisy(anchors, truth, 0.05, &rng);
  for (int i : {1, 5, 6, 11}) obs[static_cast<size_t>(i)].range += 0.8 + 0.3 * i / 11.0;
  SolverOptions o;
  o.rejection = OutlierRejection::kAuto;  // RANSAC above 8 observations
  const Solution s = SolveToa2D(obs.data(), N(obs), 1.0, o);
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s.rejected, (1u << 1) | (1u << 5) | (1u << 6) | (1u << 11));
  // 12 LOS ranges of 5 cm: about 3 cm (1 sigma per axis); 10 cm is > 3 sigma.
  EXPECT_LT((s.pos - truth).norm(), 0.1);
}

TEST(SolveToa2D, NlosHintAndHuberLossShrinkTheBias) {
  const Vec3 truth(6.3, 12.9, 1.0);
  auto obs = Exact(Room2D(), truth);
  obs[2].range += 1.0;
  const double plain = (SolveToa2D(obs.data(), N(obs), 1.0, SolverOptions{}).pos - truth).norm();
  auto hinted = obs;
  hinted[2].nlos_hint = true;  // weight / 9
  const double hint =
      (SolveToa2D(hinted.data(), N(hinted), 1.0, SolverOptions{}).pos - truth).norm();
  SolverOptions huber;
  huber.loss = RobustLoss::kHuber;
  const double hub = (SolveToa2D(obs.data(), N(obs), 1.0, huber).pos - truth).norm();
  SolverOptions cauchy;
  cauchy.loss = RobustLoss::kCauchy;
  const double cau = (SolveToa2D(obs.data(), N(obs), 1.0, cauchy).pos - truth).norm();
  EXPECT_LT(hint, 0.5 * plain);
  EXPECT_LT(hub, 0.5 * plain);
  EXPECT_LT(cau, 0.1 * plain);  // Cauchy's weight falls as 1 / u^2: near zero for 20 sigmas
}

TEST(SolveToa2D, AnInitialGuessGivesTheSameAnswer) {
  std::mt19937_64 rng(11);
  const Vec3 truth(15, 3, 1);
  const auto obs = Noisy(Room2D(), truth, 0.05, &rng);
  const Solution a = SolveToa2D(obs.data(), N(obs), 1.0, SolverOptions{});
  const Vec3 init(10, 10, 1);
  const Solution b = SolveToa2D(obs.data(), N(obs), 1.0, SolverOptions{}, &init);
  ASSERT_TRUE(a.ok());
  ASSERT_TRUE(b.ok());
  EXPECT_LT((a.pos - b.pos).norm(), 1e-5);
  // One noisy fix is within a few sigma of the truth (CRB ~2.5 cm per axis here).
  EXPECT_LT((a.pos - truth).norm(), 0.15);
  EXPECT_GT(a.residual_rms, 0.0);
}

}  // namespace
}  // namespace rtls::core
