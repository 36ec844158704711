// One static tag over many epochs: every range of a dwell in one robust least-squares problem.
//   model:  d_ki = |p - a_i| + n_ki,  n_ki ~ N(0, sigma_ki^2) independent over epochs k and anchors
//   i
// minimise sum_k sum_i rho(((d_ki - |p - a_i|) / sigma_ki)^2), rho Cauchy / Huber / none, scaled in
// sigmas. The covariance is (J^T W J)^-1 at the solution, W the loss' weights rho'; with the
// residuals' own scatter folded in when asked (real ranges are rarely as good as their sigma says).
// A per-anchor bias is common to every epoch and does not average out: calibrate it first
// (anchor_calibration.h), the covariance here knows only the independent noise.
#pragma once

#include <optional>
#include <vector>

#include "core/solution.h"
#include "core/toa_solver.h"
#include "core/types.h"

namespace rtls::core {

struct StaticOptions {
  RobustLoss loss = RobustLoss::kCauchy;
  double loss_scale = 2.5;  // sigmas; Cauchy at 2.5 keeps ~96 % efficiency on Gaussian noise
  int max_iterations = 50;
  // Multiply the covariance by max(1, chi^2 / dof) of the weighted residuals.
  bool scale_cov_by_residuals = false;
  // m, 1-sigma of what is left of each anchor's bias after calibration. Common to every epoch, it
  // does not average out: the covariance gets A^-1 (sum_j s_j s_j^T bias_sigma^2) A^-1 with
  // s_j = sum over anchor j's ranges of w u / sigma^2, so that it tends to the single-epoch bound
  // at sigma = bias_sigma instead of shrinking as 1/N. 0: independent noise only.
  double bias_sigma = 0.0;
};

struct StaticEstimate {
  SolveStatus status = SolveStatus::kInvalidInput;
  Vec3 pos = Vec3::Zero();    // for a 2D solve z is the given height
  Mat3 cov = Mat3::Zero();    // m^2; the z row/column is 0 for a 2D solve
  int epochs = 0;             // epochs that contributed at least one range
  int ranges_used = 0;        // finite ranges in the problem
  double residual_rms = 0.0;  // m, over all ranges used
  double chi2_per_dof = 0.0;  // weighted, whitened residuals
  int iterations = 0;
  bool ok() const { return status == SolveStatus::kOk; }
};

// Each inner vector is one epoch's ranges (bias-corrected). `height`: solve x, y at that z (2D),
// else x, y, z. `initial` (optional) replaces the start, which is otherwise the single-epoch linear
// start of the pooled ranges' per-anchor medians. Observations that are not finite or have
// sigma <= 0 are skipped. Needs at least 3 (2D) / 4 (3D) distinct anchors.
StaticEstimate EstimateStaticPosition(const std::vector<std::vector<RangeObservation>>& epochs,
                                      std::optional<double> height, const StaticOptions& options,
                                      const Vec3* initial = nullptr);

// Batch Cramer-Rao bound at the true position p: (sum over all ranges of u u^T / sigma^2)^-1,
// restricted to x, y (planar) or x, y, z. nullopt where the information is singular.
std::optional<Mat3> StaticCrb(const std::vector<std::vector<RangeObservation>>& epochs,
                              const Vec3& p, bool planar);

}  // namespace rtls::core
