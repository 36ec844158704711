// Error statistics of a set of horizontal position errors (m): mean, RMSE, CEP50, CEP95, the share
// within given thresholds, and the empirical CDF.
//
// Percentiles interpolate linearly between order statistics (Hyndman-Fan type 7, numpy's default):
// with the n errors sorted as x_0 <= ... <= x_{n-1}, the p-quantile is x_j + f (x_{j+1} - x_j) with
// h = (n - 1) p, j = floor(h), f = h - j. So CEP50 of {1, 2, 3, 4} is 2.5, its CEP95 is 3.85.
// Non-finite inputs are skipped (not counted in n); a negative error counts by its magnitude.
// Empty input: n = 0 and every figure 0 (never NaN); `within` still lists each threshold with share
// 0.
#pragma once

#include <utility>
#include <vector>

namespace rtls::core {

struct ErrorStats {
  int n = 0;
  double mean = 0.0;
  double rmse = 0.0;
  double cep50 = 0.0;  // median error
  double cep95 = 0.0;  // 95th percentile
  double max = 0.0;
  std::vector<std::pair<double, double>> within;  // (threshold m, share of errors <= threshold)
};

// `errors` are non-negative distances; `thresholds` default to the contract's 0.08 and 0.15 m.
ErrorStats ComputeErrorStats(std::vector<double> errors,
                             const std::vector<double>& thresholds = {0.08, 0.15});

// The p-quantile (p in [0, 1], clamped) of `sorted` (ascending, finite) by the interpolation above;
// 0 when empty.
double Quantile(const std::vector<double>& sorted, double p);

// Empirical CDF at `points` evenly spaced quantiles q_k = k / (points - 1), k = 0 .. points - 1
// (points == 1: the maximum only): (error at q_k, share of errors <= that error) pairs, ascending.
// Empty input or points <= 0: an empty vector.
std::vector<std::pair<double, double>> EmpiricalCdf(std::vector<double> errors, int points = 50);

}  // namespace rtls::core
