#include "core/batch/toa_ceres.h"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <vector>

#include "core/batch/range_cost.h"

namespace rtls::core {
namespace {

bool ValidObservations(const RangeObservation* obs, int n) {
  if (obs == nullptr || n <= 0 || n > kMaxAnchorsPerEpoch) return false;
  for (int i = 0; i < n; ++i) {
    if (!obs[i].anchor.allFinite() || !std::isfinite(obs[i].range) ||
        !std::isfinite(obs[i].sigma) || obs[i].sigma <= 0.0) {
      return false;
    }
  }
  return true;
}

// Solves the (dims x dims) weighted normal equations of the differenced circle equations.
// Rows: -2 (a_i - a_m)^T p = rho_i^2 - rho_m^2 - (|a_i|^2 - |a_m|^2), m the weighted mean.
template <int kDims>
std::optional<Eigen::Matrix<double, kDims, 1>> LinearSolve(const RangeObservation* obs, int n,
                                                           const std::vector<double>& rho_sq,
                                                           double min_eigen_ratio) {
  using Vec = Eigen::Matrix<double, kDims, 1>;
  using Mat = Eigen::Matrix<double, kDims, kDims>;
  double wsum = 0.0;
  Vec am = Vec::Zero();
  double rhs_m = 0.0;
  for (int i = 0; i < n; ++i) {
    const double w = 1.0 / (obs[i].sigma * obs[i].sigma);
    const Vec a = obs[i].anchor.template head<kDims>();
    wsum += w;
    am += w * a;
    rhs_m += w * (rho_sq[i] - a.squaredNorm());
  }
  am /= wsum;
  rhs_m /= wsum;
  Mat ata = Mat::Zero();
  Vec atb = Vec::Zero();
  for (int i = 0; i < n; ++i) {
    const double w = 1.0 / (obs[i].sigma * obs[i].sigma);
    const Vec a = obs[i].anchor.template head<kDims>();
    // Mean of -2 a^T p + |p|^2 + |a|^2 = rho^2 subtracted: the |p|^2 term drops out.
    const Vec row = -2.0 * (a - am);
    const double rhs = (rho_sq[i] - a.squaredNorm()) - rhs_m;
    ata += w * row * row.transpose();
    atb += w * row * rhs;
  }
  Eigen::SelfAdjointEigenSolver<Mat> eig(ata);
  const double max_ev = eig.eigenvalues().maxCoeff();
  if (!(max_ev > 0.0) || eig.eigenvalues().minCoeff() < min_eigen_ratio * max_ev) {
    return std::nullopt;
  }
  const Vec p = ata.ldlt().solve(atb);
  if (!p.allFinite()) return std::nullopt;
  return p;
}

// Smallest / largest eigenvalue of the linear start's normal matrix below which the anchors count
// as collinear (2D) or too flat for a linear z (3D: a z spread of 1 % of the site's size, squared).
constexpr double kCollinearRatio = 1e-10;
constexpr double kCoplanarRatio = 1e-4;

struct SolveSpec {
  int dims = 2;
  double height = 0.0;
};

Solution SolveToaCeres(const RangeObservation* obs, int n, const SolveSpec& spec,
                       const SolverOptions& options, const Vec3* initial) {
  Solution sol;
  if (!ValidObservations(obs, n) || (initial != nullptr && !initial->allFinite()) ||
      (spec.dims == 2 && !std::isfinite(spec.height))) {
    sol.status = SolveStatus::kInvalidInput;
    return sol;
  }
  if (n < spec.dims + 1) {
    sol.status = SolveStatus::kTooFewAnchors;
    return sol;
  }
  const std::optional<double> height =
      spec.dims == 2 ? std::optional<double>(spec.height) : std::nullopt;
  Vec3 start;
  if (initial != nullptr) {
    start = *initial;
  } else {
    const std::optional<Vec3> lin = LinearToaStart(obs, n, height);
    if (!lin) {
      sol.status = SolveStatus::kDegenerateGeometry;
      return sol;
    }
    start = *lin;
  }
  if (spec.dims == 2) start.z() = spec.height;

  double x[3] = {start.x(), start.y(), start.z()};
  ceres::Problem::Options problem_options;
  ceres::Problem problem(problem_options);
  for (int i = 0; i < n; ++i) {
    const double sigma = EffectiveSigma(obs[i]);
    ceres::CostFunction* cost =
        spec.dims == 2
            ? batch::RangeCost<2>::Create(obs[i].anchor, obs[i].range, sigma, spec.height)
            : batch::RangeCost<3>::Create(obs[i].anchor, obs[i].range, sigma);
    problem.AddResidualBlock(cost, batch::MakeLoss(options.loss, options.loss_scale), x);
  }
  ceres::Solver::Options solver_options;
  solver_options.linear_solver_type = ceres::DENSE_QR;
  solver_options.max_num_iterations = std::max(options.max_iterations, 50);
  solver_options.function_tolerance = 1e-14;
  solver_options.gradient_tolerance = 1e-14;
  // Ceres' parameter tolerance is relative to |x|: a site's coordinates are tens of metres at most.
  solver_options.parameter_tolerance = std::min(options.step_tolerance, 1e-6) * 1e-3;
  solver_options.logging_type = ceres::SILENT;
  solver_options.minimizer_progress_to_stdout = false;
  solver_options.num_threads = 1;
  ceres::Solver::Summary summary;
  ceres::Solve(solver_options, &problem, &summary);

  sol.pos = Vec3(x[0], x[1], spec.dims == 2 ? spec.height : x[2]);
  sol.iterations = std::max(0, static_cast<int>(summary.iterations.size()) - 1);
  sol.used = n;
  Mat3 info = Mat3::Zero();
  double sq = 0.0;
  for (int i = 0; i < n; ++i) {
    const double sigma = EffectiveSigma(obs[i]);
    const double r = obs[i].range - (sol.pos - obs[i].anchor).norm();
    sq += r * r;
    info += batch::LossWeight(options.loss, options.loss_scale, r / sigma) *
            RangeInformation(RangeObservation{obs[i].anchor, obs[i].range, sigma, false}, sol.pos);
  }
  sol.residual_rms = std::sqrt(sq / n);
  if (!sol.pos.allFinite() || summary.termination_type == ceres::FAILURE ||
      summary.termination_type == ceres::NO_CONVERGENCE) {
    sol.status = SolveStatus::kNotConverged;
    return sol;
  }
  const std::optional<Mat3> cov = InvertInformation(info, spec.dims);
  if (!cov) {
    sol.status = SolveStatus::kDegenerateGeometry;
    return sol;
  }
  sol.cov = *cov;
  sol.status = SolveStatus::kOk;
  if (options.coverage_margin > 0.0) {
    // The anchors' bounding box stands in for their hull: looser, but never refuses a fix inside.
    Vec2 lo = obs[0].anchor.head<2>(), hi = lo;
    for (int i = 1; i < n; ++i) {
      lo = lo.cwiseMin(obs[i].anchor.head<2>());
      hi = hi.cwiseMax(obs[i].anchor.head<2>());
    }
    const Vec2 p = sol.pos.head<2>();
    const double m = options.coverage_margin;
    if ((p.array() < lo.array() - m).any() || (p.array() > hi.array() + m).any()) {
      sol.status = SolveStatus::kOutsideCoverage;
    }
  }
  return sol;
}

}  // namespace

std::optional<Vec3> LinearToaStart(const RangeObservation* obs, int n,
                                   std::optional<double> height) {
  if (!ValidObservations(obs, n) || (height && !std::isfinite(*height))) return std::nullopt;
  std::vector<double> rho_sq(static_cast<std::size_t>(n));
  if (height) {
    if (n < 3) return std::nullopt;
    for (int i = 0; i < n; ++i) {
      const double dz = *height - obs[i].anchor.z();
      rho_sq[i] = obs[i].range * obs[i].range - dz * dz;
    }
    const auto p = LinearSolve<2>(obs, n, rho_sq, kCollinearRatio);
    if (!p) return std::nullopt;
    return Vec3(p->x(), p->y(), *height);
  }
  if (n < 4) return std::nullopt;
  for (int i = 0; i < n; ++i) rho_sq[i] = obs[i].range * obs[i].range;
  if (const auto p = LinearSolve<3>(obs, n, rho_sq, kCoplanarRatio)) return *p;
  // Coplanar anchors: x, y from the 2D equations at the anchors' mean height (the |dz|^2 term is
  // the same for every anchor and drops out of the differences), then |dz| from the mean residual.
  double zm = 0.0;
  for (int i = 0; i < n; ++i) zm += obs[i].anchor.z();
  zm /= n;
  const auto p = LinearSolve<2>(obs, n, rho_sq, kCollinearRatio);
  if (!p) return std::nullopt;
  double dz_sq = 0.0;
  for (int i = 0; i < n; ++i) {
    dz_sq += obs[i].range * obs[i].range - (*p - obs[i].anchor.head<2>()).squaredNorm();
  }
  dz_sq /= n;
  // Tags hang below ceiling anchors; a small offset keeps the Jacobian's z column non-zero.
  return Vec3(p->x(), p->y(), zm - std::max(std::sqrt(std::max(dz_sq, 0.0)), 0.1));
}

Mat3 RangeInformation(const RangeObservation& obs, const Vec3& p) {
  const Vec3 v = p - obs.anchor;
  const double norm = v.norm();
  if (!(norm > 1e-9) || !(obs.sigma > 0.0)) return Mat3::Zero();
  const Vec3 u = v / norm;
  return u * u.transpose() / (obs.sigma * obs.sigma);
}

std::optional<Mat3> InvertInformation(const Mat3& info, int dims) {
  Mat3 cov = Mat3::Zero();
  if (dims == 2) {
    const Mat2 m = info.topLeftCorner<2, 2>();
    Eigen::SelfAdjointEigenSolver<Mat2> eig(m);
    const double max_ev = eig.eigenvalues().maxCoeff();
    if (!m.allFinite() || !(max_ev > 0.0) || eig.eigenvalues().minCoeff() < 1e-12 * max_ev) {
      return std::nullopt;
    }
    cov.topLeftCorner<2, 2>() = m.inverse();
    return cov;
  }
  Eigen::SelfAdjointEigenSolver<Mat3> eig(info);
  const double max_ev = eig.eigenvalues().maxCoeff();
  if (!info.allFinite() || !(max_ev > 0.0) || eig.eigenvalues().minCoeff() < 1e-12 * max_ev) {
    return std::nullopt;
  }
  cov = info.inverse();
  return cov;
}

Solution SolveToaCeres2D(const RangeObservation* obs, int n, double height,
                         const SolverOptions& options, const Vec3* initial) {
  return SolveToaCeres(obs, n, SolveSpec{2, height}, options, initial);
}

Solution SolveToaCeres3D(const RangeObservation* obs, int n, const SolverOptions& options,
                         const Vec3* initial) {
  return SolveToaCeres(obs, n, SolveSpec{3, 0.0}, options, initial);
}

}  // namespace rtls::core
