#include "core/stats.h"

#include <algorithm>
#include <cmath>

namespace rtls::core {
namespace {

// Finite magnitudes, sorted ascending.
std::vector<double> CleanSorted(std::vector<double> errors) {
  std::size_t kept = 0;
  for (double e : errors) {
    if (std::isfinite(e)) errors[kept++] = std::abs(e);
  }
  errors.resize(kept);
  std::sort(errors.begin(), errors.end());
  return errors;
}

// Share of `sorted` that is <= x.
double ShareAtMost(const std::vector<double>& sorted, double x) {
  if (sorted.empty()) return 0.0;
  const auto count = std::upper_bound(sorted.begin(), sorted.end(), x) - sorted.begin();
  return static_cast<double>(count) / static_cast<double>(sorted.size());
}

}  // namespace

double Quantile(const std::vector<double>& sorted, double p) {
  if (sorted.empty()) return 0.0;
  if (!(p > 0.0)) return sorted.front();  // also catches NaN
  if (p >= 1.0) return sorted.back();
  const double h = static_cast<double>(sorted.size() - 1) * p;
  const auto j = static_cast<std::size_t>(std::floor(h));
  const double f = h - static_cast<double>(j);
  if (j + 1 >= sorted.size()) return sorted.back();
  return sorted[j] + f * (sorted[j + 1] - sorted[j]);
}

ErrorStats ComputeErrorStats(std::vector<double> errors, const std::vector<double>& thresholds) {
  const std::vector<double> sorted = CleanSorted(std::move(errors));
  ErrorStats stats;
  stats.n = static_cast<int>(sorted.size());
  stats.within.reserve(thresholds.size());
  for (double t : thresholds) stats.within.emplace_back(t, ShareAtMost(sorted, t));
  if (sorted.empty()) return stats;
  double sum = 0.0;
  double sum_sq = 0.0;
  for (double e : sorted) {
    sum += e;
    sum_sq += e * e;
  }
  const double n = static_cast<double>(sorted.size());
  stats.mean = sum / n;
  stats.rmse = std::sqrt(sum_sq / n);
  stats.cep50 = Quantile(sorted, 0.5);
  stats.cep95 = Quantile(sorted, 0.95);
  stats.max = sorted.back();
  return stats;
}

std::vector<std::pair<double, double>> EmpiricalCdf(std::vector<double> errors, int points) {
  const std::vector<double> sorted = CleanSorted(std::move(errors));
  std::vector<std::pair<double, double>> cdf;
  if (sorted.empty() || points <= 0) return cdf;
  cdf.reserve(static_cast<std::size_t>(points));
  for (int k = 0; k < points; ++k) {
    const double q = points == 1 ? 1.0 : static_cast<double>(k) / static_cast<double>(points - 1);
    const double x = Quantile(sorted, q);
    cdf.emplace_back(x, ShareAtMost(sorted, x));
  }
  return cdf;
}

}  // namespace rtls::core
