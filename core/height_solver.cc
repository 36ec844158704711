#include "core/height_solver.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>

namespace rtls::core {
namespace {

constexpr double kSideMargin = 1e-3;  // m: an iterate this close to the plane counts as on it

// Chi-square 99 % quantile by Wilson-Hilferty (within 1 % for dof >= 1).
double ChiSquare99(int dof) {
  if (dof <= 0) return std::numeric_limits<double>::infinity();
  const double k = dof;
  const double a = 2.0 / (9.0 * k);
  const double c = 1.0 - a + 2.326348 * std::sqrt(a);
  return k * c * c * c;
}

double SigmaOf(const RangeObservation& o) {
  return o.nlos_hint ? o.sigma * kNlosHintSigmaFactor : o.sigma;
}

struct Problem {
  const RangeObservation* obs;
  int n;
  double plane_z;
  double side;  // -1: tags below the plane, +1: above
  double prior_z;
  double prior_w;  // 1 / prior_sigma^2, 0 without a prior
};

struct Fit {
  bool ok = false;
  Vec3 p = Vec3::Zero();
  double cost = std::numeric_limits<double>::infinity();  // ranges + prior, chi-square units
  double range_cost = 0.0;
  Mat3 info = Mat3::Zero();  // J^T W J + prior at p
  int iterations = 0;
};

// Keeps p on the tags' side of the plane (a mirror image fits the ranges as well).
void ToSide(const Problem& pr, Vec3* p) {
  const double off = pr.side * (p->z() - pr.plane_z);
  if (off < kSideMargin) p->z() = pr.plane_z + pr.side * std::max(kSideMargin, -off);
}

double Cost(const Problem& pr, std::uint32_t keep, const Vec3& p, double* range_cost) {
  double c = 0.0;
  for (int i = 0; i < pr.n; ++i) {
    if (!(keep & (1u << i))) continue;
    const double s = SigmaOf(pr.obs[i]);
    const double r = pr.obs[i].range - (p - pr.obs[i].anchor).norm();
    c += r * r / (s * s);
  }
  if (range_cost) *range_cost = c;
  const double dz = p.z() - pr.prior_z;
  return c + pr.prior_w * dz * dz;
}

// Normal equations at p: info = J^T W J (+ prior), g = J^T W r (+ prior), J = d|p - a| / dp.
void Normal(const Problem& pr, std::uint32_t keep, const Vec3& p, Mat3* info, Vec3* g) {
  info->setZero();
  g->setZero();
  for (int i = 0; i < pr.n; ++i) {
    if (!(keep & (1u << i))) continue;
    const Vec3 diff = p - pr.obs[i].anchor;
    const double d = diff.norm();
    if (d < 1e-9) continue;
    const Vec3 u = diff / d;
    const double s = SigmaOf(pr.obs[i]);
    const double w = 1.0 / (s * s);
    *info += w * u * u.transpose();
    *g += w * (pr.obs[i].range - d) * u;
  }
  (*info)(2, 2) += pr.prior_w;
  (*g)(2) += pr.prior_w * (pr.prior_z - p.z());
}

Fit Refine(const Problem& pr, std::uint32_t keep, Vec3 p, int max_iterations, double tol) {
  Fit fit;
  ToSide(pr, &p);
  double cost = Cost(pr, keep, p, nullptr);
  Mat3 info;
  Vec3 g;
  int it = 0;
  for (; it < max_iterations; ++it) {
    Normal(pr, keep, p, &info, &g);
    // A little damping keeps the step finite where the height is barely observable (near the
    // plane, no prior); it does not enter the covariance.
    Mat3 damped = info;
    const double lambda = 1e-9 * std::max(1.0, info.trace());
    damped.diagonal().array() += lambda;
    const Eigen::LDLT<Mat3> ldlt(damped);
    if (ldlt.info() != Eigen::Success) return fit;
    Vec3 step = ldlt.solve(g);
    if (!step.allFinite()) return fit;
    // Backtracking: halve the step while it raises the cost (a few times at most).
    Vec3 next = p + step;
    ToSide(pr, &next);
    double next_cost = Cost(pr, keep, next, nullptr);
    for (int k = 0; k < 6 && next_cost > cost; ++k) {
      step *= 0.5;
      next = p + step;
      ToSide(pr, &next);
      next_cost = Cost(pr, keep, next, nullptr);
    }
    if (next_cost > cost) break;  // no descent left: p is the minimum
    const double moved = (next - p).norm();
    p = next;
    const double gain = cost - next_cost;
    cost = next_cost;
    if (moved < tol || gain < 1e-9 * std::max(1.0, cost)) {
      ++it;
      break;
    }
  }
  Normal(pr, keep, p, &info, &g);
  fit.ok = true;
  fit.p = p;
  fit.cost = Cost(pr, keep, p, &fit.range_cost);
  fit.info = info;
  fit.iterations = it;
  return fit;
}

// The plane model's linear start (anchors at the plane's height). False without a solution.
bool LinearStart(const Problem& pr, std::uint32_t keep, Vec3* p) {
  Mat3 a = Mat3::Zero();
  Vec3 b = Vec3::Zero();
  int used = 0;
  for (int i = 0; i < pr.n; ++i) {
    if (!(keep & (1u << i))) continue;
    const RangeObservation& o = pr.obs[i];
    const double s = SigmaOf(o);
    const double d = std::max(o.range, 1.0);
    const double w = 1.0 / (s * s * d * d);
    const Vec3 row(-2.0 * o.anchor.x(), -2.0 * o.anchor.y(), 1.0);
    const double rhs =
        o.range * o.range - o.anchor.x() * o.anchor.x() - o.anchor.y() * o.anchor.y();
    a += w * row * row.transpose();
    b += w * rhs * row;
    ++used;
  }
  if (used < 3) return false;
  const Eigen::LDLT<Mat3> ldlt(a);
  if (ldlt.info() != Eigen::Success) return false;
  const Vec3 sol = ldlt.solve(b);
  if (!sol.allFinite()) return false;
  const double dz2 = sol(2) - sol(0) * sol(0) - sol(1) * sol(1);
  double dz = 0.0;
  if (dz2 > 0.0) {
    dz = std::sqrt(dz2);
  } else if (pr.prior_w > 0.0) {
    dz = std::abs(pr.prior_z - pr.plane_z);
  }
  if (dz < 0.5) dz = 0.5;
  *p = Vec3(sol(0), sol(1), pr.plane_z + pr.side * dz);
  return true;
}

// Best fit of the kept observations from the given starts.
Fit FitFrom(const Problem& pr, std::uint32_t keep, const Vec3* starts, int n_starts,
            const SolverOptions& options) {
  Fit best;
  const int iterations = std::max(options.max_iterations, 20);
  for (int k = 0; k < n_starts; ++k) {
    const Fit f = Refine(pr, keep, starts[k], iterations, options.step_tolerance);
    if (f.ok && f.cost < best.cost) best = f;
  }
  return best;
}

// Passes the chi-square test and no kept residual is beyond outlier_sigma sigmas.
bool Consistent(const Problem& pr, std::uint32_t keep, const Fit& fit, const SolverOptions& o) {
  int used = 0;
  for (int i = 0; i < pr.n; ++i) {
    if (!(keep & (1u << i))) continue;
    ++used;
    const double r = pr.obs[i].range - (fit.p - pr.obs[i].anchor).norm();
    if (std::abs(r) > o.outlier_sigma * SigmaOf(pr.obs[i])) return false;
  }
  const int dof = used - 3 + (pr.prior_w > 0.0 ? 1 : 0);
  return fit.cost <= ChiSquare99(dof);
}

// A dropped range more than outlier_sigma sigmas *shorter* than the fit predicts is no NLOS.
bool DroppedAreLong(const Problem& pr, std::uint32_t keep, const Fit& fit, const SolverOptions& o) {
  for (int i = 0; i < pr.n; ++i) {
    if (keep & (1u << i)) continue;
    const double r = pr.obs[i].range - (fit.p - pr.obs[i].anchor).norm();
    if (r < -o.outlier_sigma * SigmaOf(pr.obs[i])) return false;
  }
  return true;
}

int PopCount(std::uint32_t m) {
  int c = 0;
  for (; m; m &= m - 1) ++c;
  return c;
}

}  // namespace

bool AnchorsAtOneHeight(const Vec3* anchors, int n, double max_plane_spread, double* plane_z) {
  if (n < 4) return false;
  double zmin = std::numeric_limits<double>::infinity();
  double zmax = -zmin;
  double zsum = 0.0;
  Vec2 mean = Vec2::Zero();
  for (int i = 0; i < n; ++i) {
    zmin = std::min(zmin, anchors[i].z());
    zmax = std::max(zmax, anchors[i].z());
    zsum += anchors[i].z();
    mean += anchors[i].head<2>();
  }
  mean /= n;
  if (zmax - zmin > max_plane_spread) return false;
  Mat2 scatter = Mat2::Zero();
  for (int i = 0; i < n; ++i) {
    const Vec2 d = anchors[i].head<2>() - mean;
    scatter += d * d.transpose();
  }
  const Eigen::SelfAdjointEigenSolver<Mat2> es(scatter, Eigen::EigenvaluesOnly);
  // Collinear in x, y: spread across the best line below 1 % of that along it.
  if (!(es.eigenvalues()(0) > 1e-4 * es.eigenvalues()(1))) return false;
  if (plane_z) *plane_z = zsum / n;
  return true;
}

Solution SolveToaHeight(const RangeObservation* obs, int n, const SolverOptions& options,
                        const HeightSolverOptions& height, const Vec3* initial) {
  Solution sol;
  if (n < 0 || n > kMaxAnchorsPerEpoch) return sol;
  for (int i = 0; i < n; ++i) {
    if (!obs[i].anchor.allFinite() || !std::isfinite(obs[i].range) || !(obs[i].sigma > 0.0) ||
        !std::isfinite(obs[i].sigma)) {
      return sol;  // kInvalidInput
    }
  }
  if (n < 4) {
    sol.status = SolveStatus::kTooFewAnchors;
    return sol;
  }
  Vec3 anchors[kMaxAnchorsPerEpoch];
  for (int i = 0; i < n; ++i) anchors[i] = obs[i].anchor;
  double plane_z = 0.0;
  if (!AnchorsAtOneHeight(anchors, n, height.max_plane_spread, &plane_z)) {
    sol.status = SolveStatus::kDegenerateGeometry;
    return sol;
  }
  Problem pr{obs,
             n,
             plane_z,
             height.tags_above ? 1.0 : -1.0,
             height.prior_z,
             height.prior_sigma > 0.0 ? 1.0 / (height.prior_sigma * height.prior_sigma) : 0.0};

  const std::uint32_t all = n == 32 ? 0xffffffffu : ((1u << n) - 1u);
  Vec3 starts[3];
  int n_starts = 0;
  Vec3 lin;
  if (LinearStart(pr, all, &lin)) {
    starts[n_starts++] = lin;
    if (pr.prior_w > 0.0) starts[n_starts++] = Vec3(lin.x(), lin.y(), pr.prior_z);
  }
  if (initial && initial->allFinite()) starts[n_starts++] = *initial;
  if (n_starts == 0) {
    sol.status = SolveStatus::kDegenerateGeometry;
    return sol;
  }
  Fit best = FitFrom(pr, all, starts, n_starts, options);
  std::uint32_t best_keep = all;
  if (!best.ok) {
    sol.status = SolveStatus::kNotConverged;
    return sol;
  }
  int iterations = best.iterations;

  if (options.rejection != OutlierRejection::kNone && n >= 5 &&
      !Consistent(pr, all, best, options)) {
    // Drop 1 (and, with 7 or more anchors, 2) observations; the first count with a consistent
    // subset wins, its least cost among them.
    const int most = n >= 7 ? 2 : 1;
    const int max_drop = options.max_rejected >= 0 ? std::min(options.max_rejected, most) : most;
    Fit fallback = best;
    std::uint32_t fallback_keep = all;
    double fallback_score = best.range_cost / std::max(1, n - 3);
    bool found = false;
    for (int drop = 1; drop <= max_drop && !found; ++drop) {
      Fit found_fit;
      std::uint32_t found_keep = 0;
      auto try_keep = [&](std::uint32_t keep) {
        const Vec3 sub_starts[2] = {best.p, starts[0]};
        const Fit f = FitFrom(pr, keep, sub_starts, 2, options);
        iterations += f.iterations;
        if (!f.ok) return;
        const double score = f.range_cost / std::max(1, PopCount(keep) - 3);
        if (score < fallback_score) {
          fallback_score = score;
          fallback = f;
          fallback_keep = keep;
        }
        if (Consistent(pr, keep, f, options) && DroppedAreLong(pr, keep, f, options) &&
            f.cost < found_fit.cost) {
          found_fit = f;
          found_keep = keep;
        }
      };
      for (int i = 0; i < n; ++i) {
        if (drop == 1) {
          try_keep(all & ~(1u << i));
          continue;
        }
        for (int j = i + 1; j < n; ++j) try_keep(all & ~(1u << i) & ~(1u << j));
      }
      if (found_keep != 0) {
        found = true;
        best = found_fit;
        best_keep = found_keep;
      }
    }
    if (!found) {
      best = fallback;
      best_keep = fallback_keep;
    }
  }

  const Eigen::LDLT<Mat3> ldlt(best.info);
  const Eigen::SelfAdjointEigenSolver<Mat3> es(best.info, Eigen::EigenvaluesOnly);
  const double lo = es.eigenvalues()(0), hi = es.eigenvalues()(2);
  if (ldlt.info() != Eigen::Success || !(lo > 0.0) || hi / lo > 1e10) {
    sol.status = SolveStatus::kDegenerateGeometry;
    return sol;
  }
  sol.status = SolveStatus::kOk;
  sol.pos = best.p;
  sol.cov = ldlt.solve(Mat3::Identity());
  sol.cov = 0.5 * (sol.cov + sol.cov.transpose()).eval();
  sol.used = PopCount(best_keep);
  sol.rejected = all & ~best_keep;
  double sum_sq = 0.0;
  for (int i = 0; i < n; ++i) {
    if (!(best_keep & (1u << i))) continue;
    const double r = obs[i].range - (best.p - obs[i].anchor).norm();
    sum_sq += r * r;
  }
  sol.residual_rms = std::sqrt(sum_sq / std::max(1, sol.used));
  sol.iterations = iterations;
  return sol;
}

double HeightCrb(const Vec3* anchors, int n, const Vec3& p, double sigma) {
  Mat3 info = Mat3::Zero();
  for (int i = 0; i < n; ++i) {
    const Vec3 diff = p - anchors[i];
    const double d = diff.norm();
    if (d < 1e-9) continue;
    const Vec3 u = diff / d;
    info += u * u.transpose();
  }
  const Eigen::LDLT<Mat3> ldlt(info);
  const Eigen::SelfAdjointEigenSolver<Mat3> es(info, Eigen::EigenvaluesOnly);
  if (ldlt.info() != Eigen::Success || !(es.eigenvalues()(0) > 1e-12 * es.eigenvalues()(2))) {
    return std::numeric_limits<double>::infinity();
  }
  const Mat3 cov = ldlt.solve(Mat3::Identity());
  return std::sqrt(std::max(0.0, cov(2, 2))) * sigma;
}

}  // namespace rtls::core
