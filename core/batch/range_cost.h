// Range measurement model, as Ceres residuals. Included only by core/batch/*.cc (Ceres stays
// private).
//
//   d_i = (1 + s_i) |p - a_i| + b_i + n_i,   n_i ~ N(0, sigma_i^2)
//
// d_i measured range (m), p tag position, a_i anchor position, b_i the anchor's range bias (m,
// measured minus true; antenna delay plus the LOS-path excess), s_i a range-proportional scale
// error (clock offset; 0 unless calibrated), sigma_i the range's standard deviation. Every residual
// is whitened, r_i = (d_i - b_i - (1 + s_i) |p - a_i|) / sigma_i, so a robust loss' scale is in
// units of sigma.
#pragma once

#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>

#include "core/solution.h"
#include "core/types.h"

namespace rtls::core::batch {

// |v| with a derivative that stays finite at v = 0 (a tag exactly on an anchor): Ceres' Jet sqrt
// would divide by zero there.
template <typename T>
T SafeNorm(const T& x, const T& y, const T& z) {
  const T sq = x * x + y * y + z * z;
  if (sq < T(1e-18)) return T(1e-9) + x * T(0) + y * T(0) + z * T(0);
  return ceres::sqrt(sq);
}

// Position residual of one range with the anchor and bias known (bias already removed from
// `range`). kDim 2: the parameter block is (x, y) and z is the fixed `height`; kDim 3: (x, y, z).
template <int kDim>
class RangeCost {
 public:
  static_assert(kDim == 2 || kDim == 3, "RangeCost solves 2D or 3D positions");

  RangeCost(const Vec3& anchor, double range, double sigma, double height = 0.0)
      : anchor_(anchor), range_(range), inv_sigma_(1.0 / sigma), height_(height) {}

  template <typename T>
  bool operator()(const T* p, T* residual) const {
    const T dx = p[0] - T(anchor_.x());
    const T dy = p[1] - T(anchor_.y());
    const T dz = (kDim == 3 ? p[kDim - 1] : T(height_)) - T(anchor_.z());
    residual[0] = (T(range_) - SafeNorm(dx, dy, dz)) * T(inv_sigma_);
    return true;
  }

  // Caller (a ceres::Problem) owns the returned cost function.
  static ceres::CostFunction* Create(const Vec3& anchor, double range, double sigma,
                                     double height = 0.0) {
    return new ceres::AutoDiffCostFunction<RangeCost, 1, kDim>(
        new RangeCost(anchor, range, sigma, height));
  }

 private:
  Vec3 anchor_;
  double range_;
  double inv_sigma_;
  double height_;
};

// Calibration residual of one range from a tag at a known position: parameter blocks are the
// anchor's bias b (1), its scale s (1) and its position a (3). Blocks the calibration does not
// estimate are held constant in the problem.
class CalibrationRangeCost {
 public:
  CalibrationRangeCost(const Vec3& tag, double range, double sigma)
      : tag_(tag), range_(range), inv_sigma_(1.0 / sigma) {}

  template <typename T>
  bool operator()(const T* bias, const T* scale, const T* anchor, T* residual) const {
    const T dist =
        SafeNorm(T(tag_.x()) - anchor[0], T(tag_.y()) - anchor[1], T(tag_.z()) - anchor[2]);
    residual[0] = (T(range_) - bias[0] - (T(1.0) + scale[0]) * dist) * T(inv_sigma_);
    return true;
  }

  static ceres::CostFunction* Create(const Vec3& tag, double range, double sigma) {
    return new ceres::AutoDiffCostFunction<CalibrationRangeCost, 1, 1, 1, 3>(
        new CalibrationRangeCost(tag, range, sigma));
  }

 private:
  Vec3 tag_;
  double range_;
  double inv_sigma_;
};

// Prior on a surveyed anchor position: r = (a - a0) / sigma, 3 residuals.
class AnchorPriorCost {
 public:
  AnchorPriorCost(const Vec3& surveyed, double sigma)
      : surveyed_(surveyed), inv_sigma_(1.0 / sigma) {}

  template <typename T>
  bool operator()(const T* anchor, T* residual) const {
    for (int k = 0; k < 3; ++k) residual[k] = (anchor[k] - T(surveyed_[k])) * T(inv_sigma_);
    return true;
  }

  static ceres::CostFunction* Create(const Vec3& surveyed, double sigma) {
    return new ceres::AutoDiffCostFunction<AnchorPriorCost, 3, 3>(
        new AnchorPriorCost(surveyed, sigma));
  }

 private:
  Vec3 surveyed_;
  double inv_sigma_;
};

// The Ceres loss for a RobustLoss choice; `scale` in whitened units (sigmas). nullptr for kNone.
// Caller (a ceres::Problem) owns it.
inline ceres::LossFunction* MakeLoss(RobustLoss loss, double scale) {
  switch (loss) {
    case RobustLoss::kHuber:
      return new ceres::HuberLoss(scale);
    case RobustLoss::kCauchy:
      return new ceres::CauchyLoss(scale);
    case RobustLoss::kNone:
      break;
  }
  return nullptr;
}

// Weight rho'(r^2) that the loss gives a whitened residual r at the solution (1 for kNone): the
// share of the residual's information the robust fit keeps, used for the covariance.
inline double LossWeight(RobustLoss loss, double scale, double r) {
  const double s = r * r;
  switch (loss) {
    case RobustLoss::kHuber:
      return s <= scale * scale ? 1.0 : scale / std::sqrt(s);
    case RobustLoss::kCauchy:
      return 1.0 / (1.0 + s / (scale * scale));
    case RobustLoss::kNone:
      break;
  }
  return 1.0;
}

// The settings every batch problem here solves with (a few to a few hundred unknowns: dense, one
// thread, silent, tight tolerances); only the linear solver and the iteration cap differ.
inline ceres::Solver::Options BatchSolverOptions(ceres::LinearSolverType linear_solver,
                                                 int max_iterations) {
  ceres::Solver::Options o;
  o.linear_solver_type = linear_solver;
  o.max_num_iterations = max_iterations;
  o.function_tolerance = 1e-12;
  o.gradient_tolerance = 1e-12;
  o.parameter_tolerance = 1e-10;
  o.logging_type = ceres::SILENT;
  o.num_threads = 1;
  return o;
}

// Covariance by dense SVD with a pseudo-inverse where the problem leaves a direction open.
inline ceres::Covariance::Options PseudoInverseCovarianceOptions() {
  ceres::Covariance::Options o;
  o.algorithm_type = ceres::DENSE_SVD;
  o.null_space_rank = -1;
  return o;
}

// The factor an a-priori covariance (residuals whitened by `sigma`) is scaled by when the residuals
// scatter more than sigma says: chi^2 per degree of freedom of `sq` (sum of squared residuals,
// m^2), never below 1; 1 without a degree of freedom.
inline double Chi2Scale(double sq, double sigma, int dof) {
  return dof > 0 ? std::max(1.0, sq / (sigma * sigma) / dof) : 1.0;
}
}  // namespace rtls::core::batch
