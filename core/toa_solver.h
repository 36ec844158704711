// TOA (range) positioning of one epoch.
//   model:  d_i = |p - a_i| + n_i,  n_i ~ N(0, sigma_i^2)
// Linear least squares start (first paper's eq. 10/11, generalised to N weighted anchors), then
// Gauss-Newton on fixed-size matrices; covariance (J^T W J)^-1. 2D solves x, y at a known height.
//
// Linear start: |p - a_i|^2 = d_i^2 is linear in (p, R = |p|^2): -2 a_i^T p + R = d_i^2 - |a_i|^2.
// Eliminating R is subtracting the weighted mean equation (eq. 10/11 subtract one reference
// equation instead); weights 1 / (sigma_i^2 max(d_i, 1)^2) since var(d^2) ~ 4 d^2 sigma^2.
// Gauss-Newton with Levenberg-Marquardt damping only after a step that raised the cost; stops when
// the step is below SolverOptions::step_tolerance or 1e-4 of the standard error (step^T H step <
// 1e-8), or gains less than 1e-9 of the cost. No heap allocation anywhere in a solve.
//
// Geometry (kDegenerateGeometry, position left at zero):
// - 2D: anchors (in xy) collinear, i.e. their spread across the best line below 1 % of that along
// it;
// - 3D: anchors coplanar, spread off the best plane below 2 % of the largest spread (the typical
//   warehouse with every anchor on the ceiling): the height is then mirror-ambiguous and badly
//   conditioned; the Engine solves such sites in 2D at the tag height;
// - either: J^T W J at the solution with condition number above 1e10.
// 3D mirror: with anchors spread little in height, the linear start's z is noisy and Gauss-Newton
// may settle on the reflection of the tag in the anchors' plane. The solver also starts from the
// reflection of its first solution when that reflection is not clearly worse, and keeps the
// solution of lower cost; when the two costs are within 1 (chi-square units, i.e. the data cannot
// tell them apart) it keeps the lower one: tags sit below anchors.
//
// Robust path (SolverOptions::rejection != kNone): core/robust_estimator.h, the estimator the TDOA
// solvers share (evidence first: the all-anchor fit is kept when it passes the consistency test at
// SolverOptions::false_alarm; subsets are searched only when it fails). The TOA model: ranges are
// delay-only (NLOS lengthens them), a subset's cheap start is the linear start from per-observation
// sums (O(k) per subset), RANSAC samples minimal subsets (dims + 1) with a 2x consensus gate; at
// least dims + 2 ranges are kept (dims + 1 when max_rejected is set). A subset whose anchors are
// collinear (2D) / coplanar (3D) is never kept (it fits the tag's mirror image as well as the
// tag); a result whose kept anchors do not span the unknowns is kDegenerateGeometry.
// RobustLoss Huber/Cauchy: iteratively reweighted refits (IRLS) of the kept observations.
#pragma once

#include <limits>

#include "core/solution.h"

namespace rtls::core {

// A range with the receiver's binary NLOS hint (and no power gap) counts with this many times its
// sigma.
inline constexpr double kNlosHintSigmaFactor = 3.0;

// Graded down-weighting by the DW1000's power gap g = rssi - fp_rssi (dB): a range counts with
//   sigma * clamp(1 + (g - 3) / 2, 1, 5),
// i.e. unchanged up to 3 dB, 2x at 5 dB, 3x at 7 dB, 5x from 11 dB. Fitted to the labelled DW1000
// links of kolakowski-nlos-twr (docs/robust.md): the RMS range error beyond the LOS bias grows
// from 1.2-1.5 LOS sigmas at 2-3 dB to 2.3 at 4, 2.9 at 5, 3.3-5 at 6-10 and 5-8 at 12-14 dB; the
// graded factor halves the calibration error of the binary 3x-above-6-dB hint (Gaussian NLL 0.06
// against 0.60 nats per range; tests/core/toa_nlos_hint_test.cc).
double NlosSigmaFactor(double power_gap_db);

struct RangeObservation {
  Vec3 anchor = Vec3::Zero();
  double range = 0.0;      // m, already corrected for the anchor's bias
  double sigma = 0.05;     // m
  bool nlos_hint = false;  // the receiver's own NLOS hint; inflates sigma (kNlosHintSigmaFactor)
  // rssi - fp_rssi in dB where the receiver reports both (NaN: unknown); when finite it grades the
  // sigma (NlosSigmaFactor) and nlos_hint is not used.
  double power_gap_db = std::numeric_limits<double>::quiet_NaN();
};

// The sigma a solver uses for `obs`: sigma times the power gap's factor, or the hint's.
double EffectiveSigma(const RangeObservation& obs);

// Solves x, y with z fixed at `height`. `initial` (optional) skips the linear start.
// Bits of Solution::rejected index `obs`; n <= kMaxAnchorsPerEpoch.
Solution SolveToa2D(const RangeObservation* obs, int n, double height, const SolverOptions& options,
                    const Vec3* initial = nullptr);
// Solves x, y, z.
Solution SolveToa3D(const RangeObservation* obs, int n, const SolverOptions& options,
                    const Vec3* initial = nullptr);

// The weighted linear start alone (no iteration, no robust path): status, pos and used only.
Solution SolveToaLinear2D(const RangeObservation* obs, int n, double height);
Solution SolveToaLinear3D(const RangeObservation* obs, int n);

// Residual of one observation at p, measured minus predicted (NLOS makes it positive):
// r = d - |p - a|; `jacobian` (optional) gets dr/dp = -(p - a) / |p - a| (zero at p = a).
double ToaResidual(const RangeObservation& obs, const Vec3& p, Vec3* jacobian = nullptr);

}  // namespace rtls::core
