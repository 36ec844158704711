// The static batch over a dwell (core/batch/static_batch.h) against its Cramer-Rao bound, with NLOS
// ranges, in 3D and with a bias sigma. Ranges are simulated here with fixed seeds.
#include "core/batch/static_batch.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

namespace rtls::core {
namespace {

constexpr double kSigma = 0.05;
constexpr double kHeight = 1.0;

std::vector<Vec3> HallAnchors() {
  return {{0, 0, 3},  {20, 0, 3},  {20, 14, 3}, {0, 14, 3},
          {10, 0, 3}, {10, 14, 3}, {0, 7, 3},   {20, 7, 3}};
}

std::vector<RangeObservation> Epoch(const Vec3& p, std::mt19937_64* rng) {
  std::normal_distribution<double> noise(0.0, kSigma);
  std::vector<RangeObservation> obs;
  for (const Vec3& a : HallAnchors())
    obs.push_back({a, (p - a).norm() + noise(*rng), kSigma, false});
  return obs;
}

TEST(StaticBatch, DwellEstimateReachesItsBatchCramerRaoBound) {
  // 40 seeds x 200 epochs of 8 ranges at sigma 5 cm: the RMSE of the batch estimates over the seeds
  // against sqrt(trace CRB) of 200 epochs. Cauchy at 2.5 sigma loses ~4 % of efficiency on Gaussian
  // noise and the RMSE of 40 draws is known to ~8 %, so "within 1.2x" has margin.
  const Vec3 truth(7.3, 4.1, kHeight);
  double sq = 0.0, crb_trace = 0.0;
  const int seeds = 40;
  for (int s = 0; s < seeds; ++s) {
    std::mt19937_64 rng(1000 + static_cast<std::uint64_t>(s));
    std::vector<std::vector<RangeObservation>> epochs;
    for (int k = 0; k < 200; ++k) epochs.push_back(Epoch(truth, &rng));
    const StaticEstimate est = EstimateStaticPosition(epochs, kHeight, StaticOptions{});
    ASSERT_TRUE(est.ok()) << SolveStatusName(est.status);
    EXPECT_EQ(est.epochs, 200);
    EXPECT_EQ(est.ranges_used, 1600);
    sq += (est.pos - truth).head<2>().squaredNorm();
    const auto crb = StaticCrb(epochs, truth, true);
    ASSERT_TRUE(crb.has_value());
    crb_trace = crb->trace();
    // The estimate's own covariance is the bound at the estimate with the Cauchy weights
    // 1 / (1 + r^2 / 2.5^2) of the residuals (~0.88 on average for Gaussian ones): conservative by
    // about 13 % while the actual scatter sits at the bound (see the ratio printed below).
    EXPECT_GT(est.cov.trace() / crb_trace, 1.0);
    EXPECT_LT(est.cov.trace() / crb_trace, 1.2);
  }
  const double rmse = std::sqrt(sq / seeds);
  const double bound = std::sqrt(crb_trace);
  std::printf("static batch, 200 epochs: RMSE %.2f mm, CRB %.2f mm, ratio %.3f\n", rmse * 1e3,
              bound * 1e3, rmse / bound);
  EXPECT_LT(rmse, 1.2 * bound);
  EXPECT_GT(rmse, 0.7 * bound);  // not suspiciously better than the bound either
}

TEST(StaticBatch, CauchyLossKeepsTheDwellOnTargetWithNlosRanges) {
  // Anchor 2 is NLOS in 20 % of the epochs (0.5-1.5 m long): least squares is pulled by centimetres
  // (0.2 x 1 m of mean excess on one range), the Cauchy batch stays within 1 cm (an outlier at 20
  // sigma keeps ~1.5 % of the pull it has in least squares).
  const Vec3 truth(12.0, 9.0, kHeight);
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> extra(0.5, 1.5);
  std::vector<std::vector<RangeObservation>> epochs;
  for (int k = 0; k < 300; ++k) {
    auto e = Epoch(truth, &rng);
    if (k % 5 == 0) e[2].range += extra(rng);
    epochs.push_back(e);
  }
  StaticOptions ls;
  ls.loss = RobustLoss::kNone;
  const StaticEstimate plain = EstimateStaticPosition(epochs, kHeight, ls);
  const StaticEstimate robust = EstimateStaticPosition(epochs, kHeight, StaticOptions{});
  ASSERT_TRUE(plain.ok());
  ASSERT_TRUE(robust.ok());
  std::printf("NLOS dwell: least squares off by %.1f mm, Cauchy by %.1f mm\n",
              (plain.pos - truth).norm() * 1e3, (robust.pos - truth).norm() * 1e3);
  EXPECT_GT((plain.pos - truth).norm(), 0.02);
  EXPECT_LT((robust.pos - truth).norm(), 0.01);
}

TEST(StaticBatch, ThreeDimensionalDwellNeedsAnchorsOffThePlane) {
  auto anchors = HallAnchors();
  const Vec3 truth(5.0, 5.0, 1.3);
  std::mt19937_64 rng(9);
  std::normal_distribution<double> noise(0.0, kSigma);
  std::vector<std::vector<RangeObservation>> epochs;
  anchors[4].z() = 6.0;
  anchors[5].z() = 6.0;
  for (int k = 0; k < 100; ++k) {
    std::vector<RangeObservation> e;
    for (const Vec3& a : anchors) e.push_back({a, (truth - a).norm() + noise(rng), kSigma, false});
    epochs.push_back(e);
  }
  const StaticEstimate est = EstimateStaticPosition(epochs, std::nullopt, StaticOptions{});
  ASSERT_TRUE(est.ok()) << SolveStatusName(est.status);
  // 100 epochs: the CRB is a few mm per axis, z the weakest; allow 5 sigma.
  const auto crb = StaticCrb(epochs, truth, false);
  ASSERT_TRUE(crb.has_value());
  EXPECT_LT((est.pos - truth).norm(), 5.0 * std::sqrt(crb->trace()));
  EXPECT_GT(est.cov(2, 2), 0.0);
}

TEST(StaticBatch, BiasSigmaKeepsTheCovarianceFromShrinkingAsOneOverN) {
  // 1000 epochs at sigma 5 cm, bias_sigma 3 cm, no loss (weights 1): with s_j = N u_j / sigma^2 and
  // A = N sum u u^T / sigma^2 the bias term A^-1 (sum s s^T) A^-1 sigma_b^2 is sigma_b^2 (sum u
  // u^T)^-1, the single-epoch bound at sigma = 3 cm. So trace = CRB_1000(5 cm) + CRB_1(3 cm).
  const Vec3 truth(6.0, 10.0, kHeight);
  std::mt19937_64 rng(12);
  std::vector<std::vector<RangeObservation>> epochs;
  for (int k = 0; k < 1000; ++k) epochs.push_back(Epoch(truth, &rng));
  StaticOptions options;
  options.loss = RobustLoss::kNone;
  options.bias_sigma = 0.03;
  const StaticEstimate est = EstimateStaticPosition(epochs, kHeight, options);
  ASSERT_TRUE(est.ok());
  std::vector<RangeObservation> one = epochs[0];
  for (auto& o : one) o.sigma = 0.03;
  const double expected =
      StaticCrb(epochs, est.pos, true)->trace() + StaticCrb({one}, est.pos, true)->trace();
  EXPECT_NEAR(est.cov.trace() / expected, 1.0, 1e-6);
  EXPECT_EQ(est.cov(2, 2), 0.0);
}

TEST(StaticBatch, EmptyOrTooFewAnchorsIsReported) {
  EXPECT_EQ(EstimateStaticPosition({}, kHeight, StaticOptions{}).status,
            SolveStatus::kTooFewAnchors);
  std::mt19937_64 rng(1);
  auto e = Epoch(Vec3(3, 3, kHeight), &rng);
  e.resize(2);
  EXPECT_EQ(EstimateStaticPosition({e, e}, kHeight, StaticOptions{}).status,
            SolveStatus::kTooFewAnchors);
}

}  // namespace
}  // namespace rtls::core
