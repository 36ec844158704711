// Error statistics of a set of horizontal position errors (m): mean, RMSE, CEP50, CEP95, the share
// within given thresholds, and the empirical CDF.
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

// Empirical CDF at `points` evenly spaced quantiles: (error, share <= error) pairs, sorted.
std::vector<std::pair<double, double>> EmpiricalCdf(std::vector<double> errors, int points = 50);

}  // namespace rtls::core
