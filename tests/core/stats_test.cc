#include "core/stats.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <vector>

namespace rtls::core {
namespace {

TEST(ErrorStats, EmptyInputGivesZerosAndNoNaN) {
  const ErrorStats s = ComputeErrorStats({});
  EXPECT_EQ(s.n, 0);
  EXPECT_EQ(s.mean, 0.0);
  EXPECT_EQ(s.rmse, 0.0);
  EXPECT_EQ(s.cep50, 0.0);
  EXPECT_EQ(s.cep95, 0.0);
  EXPECT_EQ(s.max, 0.0);
  // The default thresholds are still listed, each with share 0.
  ASSERT_EQ(s.within.size(), 2u);
  EXPECT_EQ(s.within[0].first, 0.08);
  EXPECT_EQ(s.within[0].second, 0.0);
  EXPECT_EQ(s.within[1].first, 0.15);
  EXPECT_EQ(s.within[1].second, 0.0);
}

TEST(ErrorStats, FourErrorsGiveHandDerivedFigures) {
  // errors (unsorted) 0.04, 0.01, 0.03, 0.02:
  // mean = 0.10 / 4 = 0.025; rmse = sqrt((1 + 4 + 9 + 16) e-4 / 4) = sqrt(7.5e-4) = 0.0273861;
  // CEP50: h = 3 * 0.5 = 1.5 -> 0.02 + 0.5 * 0.01 = 0.025; CEP95: h = 2.85 -> 0.03 + 0.85 * 0.01 =
  // 0.0385; within 0.025: {0.01, 0.02} = 0.5; within 0.03: three of four = 0.75 (<= is inclusive).
  const ErrorStats s = ComputeErrorStats({0.04, 0.01, 0.03, 0.02}, {0.025, 0.03, 1.0});
  EXPECT_EQ(s.n, 4);
  EXPECT_NEAR(s.mean, 0.025, 1e-15);
  EXPECT_NEAR(s.rmse, std::sqrt(7.5e-4), 1e-15);
  EXPECT_NEAR(s.cep50, 0.025, 1e-15);
  EXPECT_NEAR(s.cep95, 0.0385, 1e-15);
  EXPECT_EQ(s.max, 0.04);
  ASSERT_EQ(s.within.size(), 3u);
  EXPECT_EQ(s.within[0].second, 0.5);
  EXPECT_EQ(s.within[1].second, 0.75);
  EXPECT_EQ(s.within[2].second, 1.0);
}

TEST(ErrorStats, OneErrorIsItsOwnEveryPercentile) {
  // n = 1: h = 0 for every p, so CEP50 = CEP95 = max = mean = rmse = the error.
  const ErrorStats s = ComputeErrorStats({0.3});
  EXPECT_EQ(s.n, 1);
  EXPECT_EQ(s.cep50, 0.3);
  EXPECT_EQ(s.cep95, 0.3);
  EXPECT_EQ(s.rmse, 0.3);
  EXPECT_EQ(s.within[1].second, 0.0);  // 0.3 > 0.15
}

TEST(ErrorStats, NonFiniteErrorsAreSkippedAndNegativeOnesCountByMagnitude) {
  // {NaN, inf, -0.2, 0.4} -> {0.2, 0.4}: n = 2, mean 0.3, CEP50 = 0.3 (h = 0.5).
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const ErrorStats s = ComputeErrorStats({nan, inf, -0.2, 0.4});
  EXPECT_EQ(s.n, 2);
  EXPECT_NEAR(s.mean, 0.3, 1e-15);
  EXPECT_NEAR(s.cep50, 0.3, 1e-15);
  EXPECT_EQ(s.max, 0.4);
}

TEST(Quantile, InterpolatesBetweenOrderStatisticsAndClampsP) {
  // sorted {0, 10}: p = 0.25 -> h = 0.25 -> 2.5; p < 0 -> first; p > 1 -> last.
  const std::vector<double> sorted = {0.0, 10.0};
  EXPECT_DOUBLE_EQ(Quantile(sorted, 0.25), 2.5);
  EXPECT_EQ(Quantile(sorted, -1.0), 0.0);
  EXPECT_EQ(Quantile(sorted, 2.0), 10.0);
  EXPECT_EQ(Quantile({}, 0.5), 0.0);
}

TEST(EmpiricalCdf, FivePointsOfFiveErrorsAreTheOrderStatistics) {
  // errors 5, 1, 4, 2, 3 with 5 points: q = 0, .25, .5, .75, 1 -> h = 0..4, exactly the order
  // statistics 1..5, and the share <= each is 1/5 .. 5/5.
  const auto cdf = EmpiricalCdf({5, 1, 4, 2, 3}, 5);
  ASSERT_EQ(cdf.size(), 5u);
  for (int k = 0; k < 5; ++k) {
    EXPECT_DOUBLE_EQ(cdf[k].first, k + 1.0);
    EXPECT_DOUBLE_EQ(cdf[k].second, (k + 1) / 5.0);
  }
}

TEST(EmpiricalCdf, InterpolatedPointsCountTheShareAtOrBelow) {
  // errors {1, 2} with 3 points: q = 0 -> 1 (share 0.5), q = 0.5 -> 1.5 (share 0.5), q = 1 -> 2
  // (share 1).
  const auto cdf = EmpiricalCdf({2, 1}, 3);
  ASSERT_EQ(cdf.size(), 3u);
  EXPECT_DOUBLE_EQ(cdf[0].first, 1.0);
  EXPECT_DOUBLE_EQ(cdf[0].second, 0.5);
  EXPECT_DOUBLE_EQ(cdf[1].first, 1.5);
  EXPECT_DOUBLE_EQ(cdf[1].second, 0.5);
  EXPECT_DOUBLE_EQ(cdf[2].first, 2.0);
  EXPECT_DOUBLE_EQ(cdf[2].second, 1.0);
}

TEST(EmpiricalCdf, EmptyInputOrNoPointsGiveAnEmptyCurve) {
  EXPECT_TRUE(EmpiricalCdf({}).empty());
  EXPECT_TRUE(EmpiricalCdf({1.0}, 0).empty());
  // One point: the maximum with share 1.
  const auto one = EmpiricalCdf({3.0, 1.0}, 1);
  ASSERT_EQ(one.size(), 1u);
  EXPECT_EQ(one[0].first, 3.0);
  EXPECT_EQ(one[0].second, 1.0);
}

}  // namespace
}  // namespace rtls::core
