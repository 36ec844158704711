// Per-anchor range calibration from tags at known positions (reference tags, a surveyed walk, or
// truth from motion capture).
//   model:  d_kj = (1 + s_j) |p_k - a_j| + b_j + n_kj          (core/batch/range_cost.h)
// minimise sum_kj rho(((d_kj - b_j - (1 + s_j) |p_k - a_j|) / sigma)^2) over the biases b_j, and
// optionally the scales s_j and the anchor positions a_j (with a Gaussian prior at the surveyed
// position, which keeps them observable). Corrected range: (d - b_j) / (1 + s_j).
#pragma once

#include <vector>

#include "core/solution.h"
#include "core/types.h"

namespace rtls::core {

struct AnchorRange {
  int anchor = 0;  // index into the anchors given to the calibration
  double d = 0.0;  // measured range, m
};

// One epoch of a tag at a known position.
struct CalibrationEpoch {
  Vec3 tag = Vec3::Zero();
  std::vector<AnchorRange> ranges;
};

struct CalibrationOptions {
  double range_sigma = 0.05;  // m, one range's noise
  RobustLoss loss = RobustLoss::kHuber;
  double loss_scale = 2.0;             // sigmas
  bool estimate_scale = false;         // also s_j
  bool estimate_positions = false;     // also a_j, with the prior below
  double position_prior_sigma = 0.05;  // m, per coordinate
  int max_iterations = 100;
};

struct AnchorCalibration {
  SolveStatus status = SolveStatus::kInvalidInput;
  std::vector<double> bias;        // m, per anchor (0 where an anchor had no range)
  std::vector<double> bias_sigma;  // m, 1-sigma from the problem's covariance
  std::vector<double> scale;       // per anchor, 0 unless estimated
  std::vector<double> scale_sigma;
  std::vector<Vec3> anchors;  // the given positions, or the estimated ones
  std::vector<int> ranges_per_anchor;
  int ranges_used = 0;
  double rms_before = 0.0;  // m, of d - |p - a| with the given anchors and no correction
  double rms_after = 0.0;   // m, of the model's residual at the solution
  bool ok() const { return status == SolveStatus::kOk; }
  // A measured range to anchor j with this calibration removed.
  double Correct(int anchor, double d) const {
    return (d - bias[static_cast<std::size_t>(anchor)]) /
           (1.0 + scale[static_cast<std::size_t>(anchor)]);
  }
};

// `anchors`: surveyed positions; ranges with an anchor index outside them, or not finite, are
// skipped. An anchor without ranges keeps bias 0 and sigma 0.
AnchorCalibration CalibrateAnchorBiases(const std::vector<CalibrationEpoch>& epochs,
                                        const std::vector<Vec3>& anchors,
                                        const CalibrationOptions& options);

}  // namespace rtls::core
