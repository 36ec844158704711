// Ceres reference solver of the single-epoch TOA problem, the yardstick the Eigen fast path
// (core/toa_solver.h) is tested against, and the building blocks the batch problems share.
//   model:  d_i = |p - a_i| + n_i,  n_i ~ N(0, sigma_i^2)   (core/batch/range_cost.h)
// Levenberg-Marquardt (dense QR) to tight tolerances, optional Huber / Cauchy loss in units of
// sigma. No outlier rejection here: SolverOptions::rejection is ignored (the fast path owns that).
// A range with nlos_hint counts with kNlosHintSigmaFactor (core/toa_solver.h) times its sigma, as
// there. This header stays free of Ceres so that callers do not parse its headers.
#pragma once

#include <optional>

#include "core/solution.h"
#include "core/toa_solver.h"
#include "core/types.h"

namespace rtls::core {

// Solves x, y with z fixed at `height`; `initial` (optional) replaces the linear start.
// Bits of Solution::rejected are never set. Needs n >= 3.
Solution SolveToaCeres2D(const RangeObservation* obs, int n, double height,
                         const SolverOptions& options, const Vec3* initial = nullptr);
// Solves x, y, z. Needs n >= 4 and anchors that are not all coplanar-collinear; with coplanar
// anchors the mirror image is ambiguous, the start (below the anchors' plane) decides.
Solution SolveToaCeres3D(const RangeObservation* obs, int n, const SolverOptions& options,
                         const Vec3* initial = nullptr);

// Linear least-squares start (first paper's eq. 10/11 against the mean equation, N anchors,
// weighted by 1/sigma^2). With `height` it solves x, y at that z; without, x, y, z, falling back to
// a 2D start below the anchors' mean height when they are (nearly) coplanar. nullopt when the
// anchors are degenerate (collinear for 2D) or the input is not finite.
std::optional<Vec3> LinearToaStart(const RangeObservation* obs, int n,
                                   std::optional<double> height);

// Fisher information of one range at p about (x, y, z): u u^T / sigma^2 with u the unit vector from
// the anchor to p. The Cramer-Rao bound of a set of ranges is the inverse of the sum.
Mat3 RangeInformation(const RangeObservation& obs, const Vec3& p);

// Inverse of an information matrix restricted to the first `dims` (2 or 3) coordinates; the other
// rows/columns are 0. nullopt when it is singular or badly conditioned (reciprocal condition
// number below 1e-12).
std::optional<Mat3> InvertInformation(const Mat3& info, int dims);

}  // namespace rtls::core
