#include "core/robust_estimator.h"

namespace rtls::core::robust {

long Choose(int n, int k) {
  if (k < 0 || k > n) return 0;
  long c = 1;
  for (int i = 1; i <= k; ++i) {
    c = c * (n - k + i) / i;
    if (c > (1L << 40)) return 1L << 40;
  }
  return c;
}

double NormalQuantile(double p) {
  if (!(p > 0.0)) return -kInf;
  if (!(p < 1.0)) return kInf;
  static constexpr double a[] = {-3.969683028665376e+01, 2.209460984245205e+02,
                                 -2.759285104469687e+02, 1.383577518672690e+02,
                                 -3.066479806614716e+01, 2.506628277459239e+00};
  static constexpr double b[] = {-5.447609879822406e+01, 1.615858368580409e+02,
                                 -1.556989798598866e+02, 6.680131188771972e+01,
                                 -1.328068155288572e+01};
  static constexpr double c[] = {-7.784894002430293e-03, -3.223964580411365e-01,
                                 -2.400758277161838e+00, -2.549732539343734e+00,
                                 4.374664141464968e+00,  2.938163982698783e+00};
  static constexpr double d[] = {7.784695709041462e-03, 3.224671290700398e-01,
                                 2.445134137142996e+00, 3.754408661907416e+00};
  const double lo = 0.02425;
  if (p < lo) {
    const double q = std::sqrt(-2.0 * std::log(p));
    return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
           ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1.0);
  }
  if (p > 1.0 - lo) return -NormalQuantile(1.0 - p);
  const double q = p - 0.5;
  const double r = q * q;
  return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
         (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1.0);
}

double ChiSquareQuantile(int dof, double p) {
  if (dof <= 0) return 0.0;
  const double v = dof;
  const double t = 1.0 - 2.0 / (9.0 * v) + NormalQuantile(p) * std::sqrt(2.0 / (9.0 * v));
  return v * t * t * t;
}

namespace {

// The quantiles the consistency test needs, by observation count (see the header).
struct GateTable {
  double false_alarm = -1.0;
  double outlier_sigma = -1.0;
  double gate[kMaxAnchorsPerEpoch + 1] = {};
  double consistency[kMaxAnchorsPerEpoch + 1] = {};
};

double GateOf(const SolverOptions& o, int used) {
  const double bonferroni = NormalQuantile(1.0 - o.false_alarm / (2.0 * std::max(used, 1)));
  return std::max(o.outlier_sigma, bonferroni);
}

const GateTable& Table(const SolverOptions& o) {
  thread_local GateTable t;
  if (t.false_alarm != o.false_alarm || t.outlier_sigma != o.outlier_sigma) {
    for (int k = 0; k <= kMaxAnchorsPerEpoch; ++k) {
      t.gate[k] = GateOf(o, k);
      t.consistency[k] = ChiSquareQuantile(k, 1.0 - o.false_alarm);
    }
    t.false_alarm = o.false_alarm;
    t.outlier_sigma = o.outlier_sigma;
  }
  return t;
}

}  // namespace

double ResidualGate(const SolverOptions& o, int used) {
  if (used < 0 || used > kMaxAnchorsPerEpoch) return GateOf(o, used);
  return Table(o).gate[used];
}

double ConsistencyQuantile(const SolverOptions& o, int dof) {
  if (dof <= 0) return 0.0;
  if (dof > kMaxAnchorsPerEpoch) return ChiSquareQuantile(dof, 1.0 - o.false_alarm);
  return Table(o).consistency[dof];
}

double ChiSquare99(int dof) {
  if (dof <= 0) return 0.0;
  if (dof > kMaxAnchorsPerEpoch) return ChiSquareQuantile(dof, 0.99);
  struct Chi99 {
    double q[kMaxAnchorsPerEpoch + 1];
  };
  static const Chi99 t = [] {
    Chi99 c{};
    for (int k = 0; k <= kMaxAnchorsPerEpoch; ++k) c.q[k] = ChiSquareQuantile(k, 0.99);
    return c;
  }();
  return t.q[dof];
}

double LossWeight(const SolverOptions& o, double u) {
  const double k = o.loss_scale > 0.0 ? o.loss_scale : 1.5;
  const double a = std::abs(u);
  switch (o.loss) {
    case RobustLoss::kHuber:
      return a <= k ? 1.0 : k / a;
    case RobustLoss::kCauchy:
      return 1.0 / (1.0 + (a / k) * (a / k));
    case RobustLoss::kNone:
      break;
  }
  return 1.0;
}

int MaxDrop(int n, int min_keep, const SolverOptions& o) {
  int k = n - min_keep;
  if (o.max_rejected >= 0) k = std::min(k, o.max_rejected);
  return std::max(0, k);
}

}  // namespace rtls::core::robust
