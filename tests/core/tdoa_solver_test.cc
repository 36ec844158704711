#include "core/tdoa_solver.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <random>
#include <vector>

namespace rtls::core {
namespace {

// A 30 m x 20 m hall: eight anchors on the walls at mixed heights (so 3D is observable too).
std::vector<Vec3> Anchors8() {
  return {{0, 0, 3.0},   {15, 0, 5.0},  {30, 0, 3.5}, {30, 10, 6.0},
          {30, 20, 3.0}, {15, 20, 5.5}, {0, 20, 3.2}, {0, 10, 6.5}};
}

constexpr double kT0 = 0.01;  // s, the blink's emission time in the anchors' clock

// Arrivals of a blink from p, with per-anchor extra path (noise or NLOS delay) in metres.
std::vector<ArrivalObservation> Arrivals(const std::vector<Vec3>& anchors, const Vec3& p,
                                         const std::vector<double>& extra = {}, double sigma = 0.05,
                                         double t0 = kT0) {
  std::vector<ArrivalObservation> obs;
  for (std::size_t i = 0; i < anchors.size(); ++i) {
    const double e = i < extra.size() ? extra[i] : 0.0;
    obs.push_back({anchors[i], t0 + ((p - anchors[i]).norm() + e) / kSpeedOfLight, sigma});
  }
  return obs;
}

SolverOptions Plain() {
  SolverOptions o;
  o.max_iterations = 20;
  return o;
}

TEST(TdoaArrivals, NoiselessArrivalsRecoverTheTagIn2DAtItsHeight) {
  // Anchors at 3-6.5 m, tag at 1.2 m: exact data give the truth; the z offsets are in the K terms.
  const Vec3 truth(11.3, 7.9, 1.2);
  const auto obs = Arrivals(Anchors8(), truth);
  const Solution s = SolveTdoaArrivals2D(obs.data(), 8, 1.2, Plain());
  ASSERT_EQ(s.status, SolveStatus::kOk) << SolveStatusName(s.status);
  EXPECT_LT((s.pos - truth).norm(), 1e-6);
  EXPECT_EQ(s.pos.z(), 1.2);
  EXPECT_EQ(s.used, 8);
  EXPECT_EQ(s.rejected, 0u);
  EXPECT_LT(s.residual_rms, 1e-6);
  // A 2D solve leaves the z row and column of the covariance 0.
  EXPECT_EQ(s.cov(2, 2), 0.0);
  EXPECT_GT(s.cov(0, 0), 0.0);
}

TEST(TdoaArrivals, NoiselessArrivalsRecoverTheTagIn3D) {
  const Vec3 truth(21.0, 13.5, 1.0);
  const auto obs = Arrivals(Anchors8(), truth);
  const Solution s = SolveTdoaArrivals3D(obs.data(), 8, Plain());
  ASSERT_EQ(s.status, SolveStatus::kOk) << SolveStatusName(s.status);
  EXPECT_LT((s.pos - truth).norm(), 1e-6);
  EXPECT_GT(s.cov(2, 2), 0.0);
}

TEST(TdoaArrivals, ALargeCommonClockOffsetDoesNotMoveTheFix) {
  // toa near 12.5 s has an ulp of 1.8e-15 s = 0.5 um; differencing in seconds first keeps that.
  const Vec3 truth(4.0, 16.0, 1.0);
  const auto near0 = Arrivals(Anchors8(), truth, {}, 0.05, 1e-4);
  const auto late = Arrivals(Anchors8(), truth, {}, 0.05, 12.5);
  const Solution a = SolveTdoaArrivals2D(near0.data(), 8, 1.0, Plain());
  const Solution b = SolveTdoaArrivals2D(late.data(), 8, 1.0, Plain());
  ASSERT_TRUE(a.ok());
  ASSERT_TRUE(b.ok());
  EXPECT_LT((a.pos - b.pos).norm(), 1e-4);
}

TEST(TdoaArrivals, ThreeAnchorsGiveAnExactlyDeterminedFixIn2D) {
  // Two differences, two unknowns: the spherical-intersection roots of eq. 5 give the start.
  const std::vector<Vec3> anchors = {{0, 0, 3}, {25, 0, 3}, {12, 20, 3}};
  const Vec3 truth(10.0, 6.0, 1.0);
  const auto obs = Arrivals(anchors, truth);
  const Solution s = SolveTdoaArrivals2D(obs.data(), 3, 1.0, Plain());
  ASSERT_EQ(s.status, SolveStatus::kOk) << SolveStatusName(s.status);
  EXPECT_LT((s.pos - truth).norm(), 1e-6);
}

TEST(TdoaArrivals, TooFewAnchorsAreReportedNotSolved) {
  const auto obs = Arrivals(Anchors8(), Vec3(5, 5, 1));
  EXPECT_EQ(SolveTdoaArrivals2D(obs.data(), 2, 1.0, Plain()).status, SolveStatus::kTooFewAnchors);
  EXPECT_EQ(SolveTdoaArrivals3D(obs.data(), 3, Plain()).status, SolveStatus::kTooFewAnchors);
  EXPECT_EQ(SolveTdoaArrivals2D(nullptr, 0, 1.0, Plain()).status, SolveStatus::kTooFewAnchors);
}

TEST(TdoaArrivals, CollinearAnchorsIn2DAreDegenerate) {
  const std::vector<Vec3> line = {{0, 0, 3}, {10, 0, 3}, {20, 0, 3}, {30, 0, 3}};
  const auto obs = Arrivals(line, Vec3(12, 6, 1));
  const Solution s = SolveTdoaArrivals2D(obs.data(), 4, 1.0, Plain());
  EXPECT_EQ(s.status, SolveStatus::kDegenerateGeometry);
  EXPECT_TRUE(s.pos.allFinite());
  EXPECT_TRUE(s.cov.allFinite());
}

TEST(TdoaArrivals, CoplanarAnchorsIn3DAreDegenerate) {
  // All anchors at 4 m: z is determined only up to the mirror through the plane, and the linear
  // start's z column vanishes.
  std::vector<Vec3> plane = Anchors8();
  for (Vec3& a : plane) a.z() = 4.0;
  const auto obs = Arrivals(plane, Vec3(12, 6, 1));
  const Solution s = SolveTdoaArrivals3D(obs.data(), 8, Plain());
  EXPECT_EQ(s.status, SolveStatus::kDegenerateGeometry);
  EXPECT_TRUE(s.pos.allFinite());
}

TEST(TdoaArrivals, NonFiniteOrOversizedInputIsInvalid) {
  auto obs = Arrivals(Anchors8(), Vec3(5, 5, 1));
  obs[3].toa = std::nan("");
  EXPECT_EQ(SolveTdoaArrivals2D(obs.data(), 8, 1.0, Plain()).status, SolveStatus::kInvalidInput);
  obs = Arrivals(Anchors8(), Vec3(5, 5, 1));
  obs[2].sigma = 0.0;
  EXPECT_EQ(SolveTdoaArrivals2D(obs.data(), 8, 1.0, Plain()).status, SolveStatus::kInvalidInput);
  std::vector<ArrivalObservation> many(kMaxAnchorsPerEpoch + 1, obs[0]);
  EXPECT_EQ(SolveTdoaArrivals2D(many.data(), static_cast<int>(many.size()), 1.0, Plain()).status,
            SolveStatus::kInvalidInput);
}

TEST(TdoaArrivals, ATagOutsideTheAnchorsIsFlaggedWhenCoverageIsChecked) {
  const Vec3 truth(45.0, 10.0, 1.0);  // 15 m beyond the hall's x = 30 m wall
  const auto obs = Arrivals(Anchors8(), truth);
  SolverOptions o = Plain();
  o.coverage_margin = 5.0;
  const Solution s = SolveTdoaArrivals2D(obs.data(), 8, 1.0, o);
  EXPECT_EQ(s.status, SolveStatus::kOutsideCoverage);
  EXPECT_LT((s.pos - truth).norm(), 1e-4);
}

TEST(TdoaArrivalResidual, JacobianMatchesCentralDifferences) {
  const Vec3 a(3.0, -2.0, 4.0);
  const Vec3 p(7.5, 6.25, 1.1);
  const double b = -0.7;
  Eigen::Vector4d jac;
  TdoaArrivalResidual(a, 12.0, p, b, &jac);
  // The residual is rho - model, so d model / d q = -(r(q + h) - r(q - h)) / 2h.
  const double h = 1e-6;
  for (int k = 0; k < 3; ++k) {
    Vec3 dp = Vec3::Zero();
    dp(k) = h;
    const double num = -(TdoaArrivalResidual(a, 12.0, p + dp, b, nullptr) -
                         TdoaArrivalResidual(a, 12.0, p - dp, b, nullptr)) /
                       (2 * h);
    EXPECT_NEAR(jac(k), num, 1e-8) << "coordinate " << k;
  }
  const double num_b = -(TdoaArrivalResidual(a, 12.0, p, b + h, nullptr) -
                         TdoaArrivalResidual(a, 12.0, p, b - h, nullptr)) /
                       (2 * h);
  EXPECT_NEAR(jac(3), num_b, 1e-8);
}

TEST(TdoaPairResidual, JacobianMatchesCentralDifferences) {
  const PairObservation pair{Vec3(0, 0, 3), Vec3(20, 5, 5), 1.5, 0.05};
  const Vec3 p(8.0, 11.0, 1.0);
  Vec3 jac;
  TdoaPairResidual(pair, p, &jac);
  const double h = 1e-6;
  for (int k = 0; k < 3; ++k) {
    Vec3 dp = Vec3::Zero();
    dp(k) = h;
    const double num =
        -(TdoaPairResidual(pair, p + dp, nullptr) - TdoaPairResidual(pair, p - dp, nullptr)) /
        (2 * h);
    EXPECT_NEAR(jac(k), num, 1e-8) << "coordinate " << k;
  }
}

TEST(TdoaPairs, PairsAndArrivalsAgreeOnNoiselessData) {
  // Pairs against anchor 0 (dd = |p - a_i| - |p - a_0|) and a chain 1-2, 2-3, ...: both the star
  // and the chain connect every anchor, so both starts see all of them.
  const std::vector<Vec3> anchors = Anchors8();
  const Vec3 truth(17.2, 4.4, 1.0);
  const auto arrivals = Arrivals(anchors, truth);
  std::vector<PairObservation> star;
  std::vector<PairObservation> chain;
  for (std::size_t i = 1; i < anchors.size(); ++i) {
    star.push_back(
        {anchors[0], anchors[i], (truth - anchors[i]).norm() - (truth - anchors[0]).norm(), 0.05});
    chain.push_back({anchors[i - 1], anchors[i],
                     (truth - anchors[i]).norm() - (truth - anchors[i - 1]).norm(), 0.05});
  }
  const Solution a = SolveTdoaArrivals2D(arrivals.data(), 8, 1.0, Plain());
  const Solution s = SolveTdoaPairs2D(star.data(), 7, 1.0, Plain());
  const Solution c = SolveTdoaPairs2D(chain.data(), 7, 1.0, Plain());
  const Solution c3 = SolveTdoaPairs3D(chain.data(), 7, Plain());
  ASSERT_TRUE(a.ok());
  ASSERT_TRUE(s.ok());
  ASSERT_TRUE(c.ok());
  ASSERT_TRUE(c3.ok()) << SolveStatusName(c3.status);
  EXPECT_LT((a.pos - truth).norm(), 1e-6);
  EXPECT_LT((s.pos - a.pos).norm(), 1e-6);
  EXPECT_LT((c.pos - a.pos).norm(), 1e-6);
  EXPECT_LT((c3.pos - truth).norm(), 1e-6);
}

TEST(TdoaPairs, OnePairIsTooFewAndDisconnectedPairsStillSolve) {
  const std::vector<Vec3> anchors = Anchors8();
  const Vec3 truth(9.0, 9.0, 1.0);
  const auto dd = [&](int a, int b) {
    return PairObservation{anchors[a], anchors[b],
                           (truth - anchors[b]).norm() - (truth - anchors[a]).norm(), 0.05};
  };
  const PairObservation one = dd(0, 1);
  EXPECT_EQ(SolveTdoaPairs2D(&one, 1, 1.0, Plain()).status, SolveStatus::kTooFewAnchors);
  // Pairs (0,1), (1,2), (2,3) and (4,5), (5,6): the start uses the larger group of four anchors,
  // Levenberg-Marquardt then uses all five pairs.
  const std::vector<PairObservation> split = {dd(0, 1), dd(1, 2), dd(2, 3), dd(4, 5), dd(5, 6)};
  const Solution s = SolveTdoaPairs2D(split.data(), 5, 1.0, Plain());
  ASSERT_TRUE(s.ok()) << SolveStatusName(s.status);
  EXPECT_LT((s.pos - truth).norm(), 1e-6);
}

// The differenced form the solver does not use: d_i = rho_i - rho_r with the correlated covariance
// diag(s_i^2) + s_r^2 1 1^T, whitened by Sherman-Morrison, Gauss-Newton in x, y. Returns the fix
// and (J^T W J)^-1.
struct Differenced {
  Eigen::Vector2d pos;
  Eigen::Matrix2d cov;
};
Differenced SolveDifferenced2D(const std::vector<ArrivalObservation>& obs, double height,
                               Eigen::Vector2d p) {
  const int n = static_cast<int>(obs.size());
  int r = 0;
  for (int i = 1; i < n; ++i) {
    if (obs[i].toa < obs[r].toa) r = i;
  }
  const int m = n - 1;
  Eigen::VectorXd d(m);
  Eigen::VectorXd inv_var(m);
  std::vector<int> idx;
  for (int i = 0; i < n; ++i) {
    if (i == r) continue;
    const int k = static_cast<int>(idx.size());
    d(k) = kSpeedOfLight * (obs[i].toa - obs[r].toa);
    inv_var(k) = 1.0 / (obs[i].sigma * obs[i].sigma);
    idx.push_back(i);
  }
  // W = D^-1 - D^-1 1 1^T D^-1 / (1 / s_r^2 + 1^T D^-1 1).
  const double sr2 = obs[r].sigma * obs[r].sigma;
  const Eigen::MatrixXd w = Eigen::MatrixXd(inv_var.asDiagonal()) -
                            inv_var * inv_var.transpose() / (1.0 / sr2 + inv_var.sum());
  Eigen::Matrix2d info;
  for (int it = 0; it < 30; ++it) {
    const Vec3 p3(p.x(), p.y(), height);
    const Vec3 ar = obs[r].anchor;
    const Vec3 ur = (p3 - ar).normalized();
    Eigen::MatrixXd j(m, 2);
    Eigen::VectorXd res(m);
    for (int k = 0; k < m; ++k) {
      const Vec3 ai = obs[idx[k]].anchor;
      const Vec3 ui = (p3 - ai).normalized();
      res(k) = d(k) - ((p3 - ai).norm() - (p3 - ar).norm());
      j.row(k) = (ui - ur).head<2>().transpose();
    }
    info = j.transpose() * w * j;
    p += info.ldlt().solve(j.transpose() * w * res);
  }
  return {p, info.inverse()};
}

TEST(TdoaArrivals, EmissionTimeNuisanceEqualsTheWhitenedDifferences) {
  // Noisy, unequal sigmas: the arrivals solve (p, b) with diagonal weights, the test solves the
  // correlated differences; profiling b out is exactly the Sherman-Morrison whitening, so the two
  // optima and covariances agree to rounding.
  std::mt19937_64 rng(7);
  std::normal_distribution<double> unit(0.0, 1.0);
  const std::vector<Vec3> anchors = Anchors8();
  const std::vector<double> sigmas = {0.03, 0.05, 0.08, 0.04, 0.05, 0.10, 0.06, 0.05};
  for (int trial = 0; trial < 20; ++trial) {
    const Vec3 truth(3.0 + 1.2 * trial, 2.0 + 0.8 * trial, 1.0);
    std::vector<double> noise;
    for (double s : sigmas) noise.push_back(s * unit(rng));
    auto obs = Arrivals(anchors, truth, noise);
    for (std::size_t i = 0; i < obs.size(); ++i) obs[i].sigma = sigmas[i];
    const Solution s = SolveTdoaArrivals2D(obs.data(), 8, 1.0, Plain());
    ASSERT_TRUE(s.ok());
    const Differenced dref =
        SolveDifferenced2D(obs, 1.0, s.pos.head<2>() + Eigen::Vector2d(0.3, -0.2));
    EXPECT_LT((s.pos.head<2>() - dref.pos).norm(), 1e-7) << "trial " << trial;
    EXPECT_LT((s.cov.topLeftCorner<2, 2>() - dref.cov).norm(), 1e-9 * dref.cov.norm() + 1e-12)
        << "trial " << trial;
  }
}

SolverOptions Robust(OutlierRejection rejection) {
  SolverOptions o = Plain();
  o.rejection = rejection;
  return o;
}

TEST(TdoaArrivals, AnNlosDelayOnTheReferenceAnchorIsRejectedAndTheReferenceRechosen) {
  // Anchor 0 is nearest (|p - a_0| = 2.8 m, earliest); a 1.5 m NLOS delay on it shifts every
  // difference to it. Rejection drops arrival 0 (bit 0) and the other seven give the truth exactly.
  const Vec3 truth(2.0, 1.5, 1.0);
  const auto obs = Arrivals(Anchors8(), truth, {1.5});
  const Solution plain = SolveTdoaArrivals2D(obs.data(), 8, 1.0, Plain());
  ASSERT_TRUE(plain.ok());
  EXPECT_GT((plain.pos - truth).norm(), 0.3);  // the uncorrected fix is far off
  for (OutlierRejection r :
       {OutlierRejection::kEnumerate, OutlierRejection::kRansac, OutlierRejection::kAuto}) {
    const Solution s = SolveTdoaArrivals2D(obs.data(), 8, 1.0, Robust(r));
    ASSERT_TRUE(s.ok()) << SolveStatusName(s.status);
    EXPECT_EQ(s.rejected, 1u) << "rejection " << static_cast<int>(r);
    EXPECT_EQ(s.used, 7);
    EXPECT_LT((s.pos - truth).norm(), 1e-6);
  }
}

TEST(TdoaArrivals, TwoNlosArrivalsAreBothRejectedAndTheirBitsIndexTheInput) {
  // NLOS delays of 0.8 m on arrival 3 and 0.5 m on arrival 6, with 5 cm noise elsewhere: the
  // enumeration finds no consistent set without two drops and then drops exactly those.
  std::mt19937_64 rng(3);
  std::normal_distribution<double> noise(0.0, 0.05);
  std::vector<double> extra;
  for (int i = 0; i < 8; ++i) extra.push_back(noise(rng));
  extra[3] += 0.8;
  extra[6] += 0.5;
  const Vec3 truth(14.0, 9.0, 1.0);
  const auto obs = Arrivals(Anchors8(), truth, extra);
  const Solution s = SolveTdoaArrivals2D(obs.data(), 8, 1.0, Robust(OutlierRejection::kEnumerate));
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s.rejected, (1u << 3) | (1u << 6));
  EXPECT_LT((s.pos - truth).norm(), 0.15);
}

TEST(TdoaArrivals, HuberLossShrinksTheErrorOfAnUnrejectedNlosArrival) {
  const Vec3 truth(14.0, 9.0, 1.0);
  const auto obs = Arrivals(Anchors8(), truth, {0, 0, 0, 0, 1.0});
  SolverOptions huber = Plain();
  huber.loss = RobustLoss::kHuber;
  huber.max_iterations = 50;
  const Solution plain = SolveTdoaArrivals2D(obs.data(), 8, 1.0, Plain());
  const Solution robust = SolveTdoaArrivals2D(obs.data(), 8, 1.0, huber);
  ASSERT_TRUE(plain.ok());
  ASSERT_TRUE(robust.ok()) << SolveStatusName(robust.status);
  EXPECT_LT((robust.pos - truth).norm(), 0.5 * (plain.pos - truth).norm());
}

TEST(TdoaPairs, AnOutlyingPairIsRejected) {
  const std::vector<Vec3> anchors = Anchors8();
  const Vec3 truth(22.0, 15.0, 1.0);
  std::vector<PairObservation> pairs;
  for (std::size_t i = 1; i < anchors.size(); ++i) {
    pairs.push_back({anchors[i - 1], anchors[i],
                     (truth - anchors[i]).norm() - (truth - anchors[i - 1]).norm(), 0.05});
  }
  pairs[2].dd += 1.0;
  const Solution s = SolveTdoaPairs2D(pairs.data(), 7, 1.0, Robust(OutlierRejection::kEnumerate));
  ASSERT_TRUE(s.ok());
  EXPECT_EQ(s.rejected, 1u << 2);
  EXPECT_LT((s.pos - truth).norm(), 1e-6);
}

}  // namespace
}  // namespace rtls::core
