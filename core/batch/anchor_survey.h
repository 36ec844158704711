// Anchor self-survey: every anchor's position from anchor-to-anchor ranges, in one batch solve.
//   model:  d_ij = |a_i - a_j| + delta_i + delta_j + n_ij,   n_ij ~ N(0, sigma^2)
// d_ij a range anchor i measured to anchor j (m), a_i the anchors' positions, delta_i anchor i's
// antenna delay in metres of range (a nuisance: each end of a link adds its own), sigma one range's
// noise. Minimised with a robust loss over every position and delay, with the gauge (where the
// solution sits and how it is turned; the ranges fix only the shape) fixed by either
//  - three or more surveyed anchors (Anchor::surveyed), held at their positions, or
//  - a declared origin, axis and plane anchor: the origin stays where it is, the axis anchor stays
//    on the line from the origin through its given position, the plane anchor in the plane of the
//    three given positions (6 constraints: a rigid motion's).
// Anchors mounted at about one height leave z all but unobservable from their own ranges (a
// range's derivative in z is (z_i - z_j) / d); a height prior (mounting heights are easy to
// measure) keeps it: height_prior_sigma. Positions and delays come with their covariance from
// the problem (scaled by the residuals' chi^2 per degree of freedom when they scatter more than
// sigma says).
#pragma once

#include <string>
#include <vector>

#include "core/solution.h"
#include "core/types.h"

namespace rtls::core {

// One range anchor `from` measured to anchor `to` (indices into the survey's anchors).
struct AnchorRangeSample {
  int from = 0;
  int to = 0;
  double d = 0.0;  // m
};

struct SurveyGauge {
  // Indices of the origin, axis and plane anchors, or -1 (then >= 3 `fixed` anchors are needed).
  int origin = -1;
  int axis = -1;
  int plane = -1;
};

struct SurveyOptions {
  double range_sigma = 0.05;  // m, one range's noise
  RobustLoss loss = RobustLoss::kHuber;
  double loss_scale = 2.0;  // sigmas
  // A sample farther than this from its pair's median is dropped before the solve (gateways
  // report the odd wild range: the real recording has values of 1e5 m).
  double gate = 1.0;  // m; 0: no gate
  bool estimate_delays = true;
  double delay_prior_sigma = 1.0;   // m, weak prior at 0 (keeps an anchor with few links bounded)
  double height_prior_sigma = 0.0;  // m; > 0: prior on z at the given height
  int max_iterations = 200;
  SurveyGauge gauge;
};

struct SurveyPair {
  int a = 0, b = 0;     // a < b
  int n = 0;            // samples used (both directions)
  double before = 0.0;  // m, mean of d - |a_a - a_b| with the given positions and no delays
  double after = 0.0;   // m, mean residual at the solution
};

struct AnchorSurvey {
  SolveStatus status = SolveStatus::kInvalidInput;
  std::string message;              // why, when not ok
  std::vector<Vec3> pos;            // solved positions (the given ones where not solved)
  std::vector<Mat3> cov;            // m^2, zero for held anchors
  std::vector<double> delay;        // m
  std::vector<double> delay_sigma;  // m
  std::vector<int> ranges_per_anchor;
  std::vector<SurveyPair> pairs;
  int ranges_used = 0;
  int ranges_gated = 0;
  double rms_before = 0.0;  // m, of d - |a_i - a_j| with the given positions and no delays
  double rms_after = 0.0;   // m, of the model's residual at the solution
  bool ok() const { return status == SolveStatus::kOk; }
};

// `initial`: the anchors' given positions (the site file's), also the starting point; `fixed`
// (same size): the surveyed anchors. Samples with an index out of range, from == to, or a
// non-finite or non-positive d are skipped. An anchor without any range keeps its position.
AnchorSurvey SurveyAnchors(const std::vector<Vec3>& initial, const std::vector<bool>& fixed,
                           const std::vector<AnchorRangeSample>& ranges,
                           const SurveyOptions& options);

}  // namespace rtls::core
