// What a single-epoch solver returns, and the options the TOA and TDOA solvers share.
// The hot path allocates nothing: anchors are referred to by their index in the epoch's observation
// array, and the rejected ones by a bit mask (an epoch holds at most kMaxAnchorsPerEpoch anchors).
#pragma once

#include <cstdint>

#include "core/types.h"

namespace rtls::core {

inline constexpr int kMaxAnchorsPerEpoch = 32;

enum class SolveStatus {
  kOk,
  kTooFewAnchors,  // fewer usable observations than unknowns (+1 for redundancy where required)
  kDegenerateGeometry,  // e.g. collinear anchors for 2D, coplanar anchors for 3D: the normal
                        // equations are singular or ill-conditioned
  kNotConverged,        // the iteration did not meet its tolerance within the iteration limit
  kOutsideCoverage,     // converged far outside the anchors' hull, where the fix cannot be trusted
  kInvalidInput,        // a non-finite range, position or sigma
};
const char* SolveStatusName(SolveStatus status);

enum class RobustLoss { kNone, kHuber, kCauchy };
enum class OutlierRejection {
  kNone,
  kEnumerate,  // try the subsets without 1..k observations, keep the best consistent one
  kRansac,     // random minimal subsets (seeded), consensus, refit on the inliers
  kAuto,       // enumerate for small epochs, RANSAC above
};

struct SolverOptions {
  int max_iterations = 10;       // Gauss-Newton / LM iterations
  double step_tolerance = 1e-6;  // m: stop when the update is smaller than this
  RobustLoss loss = RobustLoss::kNone;
  double loss_scale = 1.5;  // in units of the observation's sigma
  OutlierRejection rejection = OutlierRejection::kNone;
  double outlier_sigma = 3.0;  // an observation is an outlier beyond this many sigmas
  // Chance that an outlier-free epoch fails the consistency test (core/robust_estimator.h): the
  // chi-square quantile and the per-observation Bonferroni gate are set from it.
  double false_alarm = 0.01;
  int max_rejected = -1;         // at most this many rejected; -1: keep at least unknowns + 2
  double coverage_margin = 0.0;  // m beyond the anchors' hull before kOutsideCoverage; 0: off
  std::uint64_t seed = 1;        // RANSAC's random stream (deterministic for a given input)
};

struct Solution {
  SolveStatus status = SolveStatus::kInvalidInput;
  Vec3 pos = Vec3::Zero();     // for a 2D solve z is the given height
  Mat3 cov = Mat3::Zero();     // position covariance, m^2; the z row/column is 0 for a 2D solve
  int used = 0;                // observations used in the final fit
  std::uint32_t rejected = 0;  // bit i set: observation i was dropped as an outlier
  double residual_rms = 0.0;   // RMS of the used observations' residuals, m
  int iterations = 0;
  bool ok() const { return status == SolveStatus::kOk; }
};

}  // namespace rtls::core
