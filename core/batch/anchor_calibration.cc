#include "core/batch/anchor_calibration.h"

#include <ceres/ceres.h>

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

#include "core/batch/range_cost.h"

namespace rtls::core {

AnchorCalibration CalibrateAnchorBiases(const std::vector<CalibrationEpoch>& epochs,
                                        const std::vector<Vec3>& anchors,
                                        const CalibrationOptions& options) {
  AnchorCalibration cal;
  const std::size_t m = anchors.size();
  cal.bias.assign(m, 0.0);
  cal.bias_sigma.assign(m, 0.0);
  cal.scale.assign(m, 0.0);
  cal.scale_sigma.assign(m, 0.0);
  cal.anchors = anchors;
  cal.ranges_per_anchor.assign(m, 0);
  if (m == 0 || !(options.range_sigma > 0.0) ||
      (options.estimate_positions && !(options.position_prior_sigma > 0.0))) {
    return cal;
  }
  for (const Vec3& a : anchors) {
    if (!a.allFinite()) return cal;
  }

  // Parameter blocks per anchor: bias (1), scale (1), position (3); Ceres keeps pointers to them.
  std::vector<double> bias(m, 0.0), scale(m, 0.0), pos(3 * m, 0.0);
  for (std::size_t j = 0; j < m; ++j) {
    for (int k = 0; k < 3; ++k) pos[3 * j + static_cast<std::size_t>(k)] = anchors[j][k];
  }
  ceres::Problem problem;
  double sq_before = 0.0;
  for (const auto& epoch : epochs) {
    if (!epoch.tag.allFinite()) continue;
    for (const auto& r : epoch.ranges) {
      if (r.anchor < 0 || static_cast<std::size_t>(r.anchor) >= m || !std::isfinite(r.d)) continue;
      const std::size_t j = static_cast<std::size_t>(r.anchor);
      problem.AddResidualBlock(
          batch::CalibrationRangeCost::Create(epoch.tag, r.d, options.range_sigma),
          batch::MakeLoss(options.loss, options.loss_scale), &bias[j], &scale[j], &pos[3 * j]);
      const double e = r.d - (epoch.tag - anchors[j]).norm();
      sq_before += e * e;
      ++cal.ranges_per_anchor[j];
      ++cal.ranges_used;
    }
  }
  if (cal.ranges_used == 0) {
    cal.status = SolveStatus::kTooFewAnchors;
    return cal;
  }
  std::vector<const double*> estimated;  // blocks whose covariance is wanted
  for (std::size_t j = 0; j < m; ++j) {
    if (cal.ranges_per_anchor[j] == 0) continue;
    estimated.push_back(&bias[j]);
    if (options.estimate_scale) {
      estimated.push_back(&scale[j]);
    } else {
      problem.SetParameterBlockConstant(&scale[j]);
    }
    if (options.estimate_positions) {
      problem.AddResidualBlock(
          batch::AnchorPriorCost::Create(anchors[j], options.position_prior_sigma), nullptr,
          &pos[3 * j]);
    } else {
      problem.SetParameterBlockConstant(&pos[3 * j]);
    }
  }
  const ceres::Solver::Options solver_options =
      batch::BatchSolverOptions(ceres::DENSE_QR, options.max_iterations);
  ceres::Solver::Summary summary;
  ceres::Solve(solver_options, &problem, &summary);

  double sq_after = 0.0;
  for (const auto& epoch : epochs) {
    if (!epoch.tag.allFinite()) continue;
    for (const auto& r : epoch.ranges) {
      if (r.anchor < 0 || static_cast<std::size_t>(r.anchor) >= m || !std::isfinite(r.d)) continue;
      const std::size_t j = static_cast<std::size_t>(r.anchor);
      const Vec3 a(pos[3 * j], pos[3 * j + 1], pos[3 * j + 2]);
      const double e = r.d - bias[j] - (1.0 + scale[j]) * (epoch.tag - a).norm();
      sq_after += e * e;
    }
  }
  cal.rms_before = std::sqrt(sq_before / cal.ranges_used);
  cal.rms_after = std::sqrt(sq_after / cal.ranges_used);
  for (std::size_t j = 0; j < m; ++j) {
    cal.bias[j] = bias[j];
    cal.scale[j] = scale[j];
    cal.anchors[j] = Vec3(pos[3 * j], pos[3 * j + 1], pos[3 * j + 2]);
  }
  if (summary.termination_type == ceres::FAILURE ||
      summary.termination_type == ceres::NO_CONVERGENCE) {
    cal.status = SolveStatus::kNotConverged;
    return cal;
  }

  // Every residual is whitened by its own sigma, so the covariance is the a-priori one in metres;
  // scaled by the residuals' chi^2 per dof when they scatter more than range_sigma says.
  // A pseudo-inverse where a scale and a bias are inseparable
  ceres::Covariance covariance(batch::PseudoInverseCovarianceOptions());
  std::vector<std::pair<const double*, const double*>> blocks;
  for (const double* b : estimated) blocks.emplace_back(b, b);
  if (!covariance.Compute(blocks, &problem)) {
    cal.status = SolveStatus::kDegenerateGeometry;
    return cal;
  }
  const int dof = cal.ranges_used - static_cast<int>(estimated.size());
  const double chi2_scale = batch::Chi2Scale(sq_after, options.range_sigma, dof);
  for (std::size_t j = 0; j < m; ++j) {
    if (cal.ranges_per_anchor[j] == 0) continue;
    double var = 0.0;
    covariance.GetCovarianceBlock(&bias[j], &bias[j], &var);
    cal.bias_sigma[j] = std::sqrt(std::max(var, 0.0) * chi2_scale);
    if (options.estimate_scale) {
      covariance.GetCovarianceBlock(&scale[j], &scale[j], &var);
      cal.scale_sigma[j] = std::sqrt(std::max(var, 0.0) * chi2_scale);
    }
  }
  cal.status = SolveStatus::kOk;
  return cal;
}

}  // namespace rtls::core
