// TOA (range) positioning of one epoch.
//   model:  d_i = |p - a_i| + n_i,  n_i ~ N(0, sigma_i^2)
// Linear least squares start (first paper's eq. 10/11, generalised to N weighted anchors), then
// Gauss-Newton on fixed-size matrices; covariance (J^T W J)^-1. 2D solves x, y at a known height.
#pragma once

#include "core/solution.h"

namespace rtls::core {

struct RangeObservation {
  Vec3 anchor = Vec3::Zero();
  double range = 0.0;   // m, already corrected for the anchor's bias
  double sigma = 0.05;  // m
  bool nlos_hint = false;  // the receiver's own NLOS hint (rssi - fp_rssi); inflates sigma
};

// Solves x, y with z fixed at `height`. `initial` (optional) skips the linear start.
Solution SolveToa2D(const RangeObservation* obs, int n, double height, const SolverOptions& options,
                    const Vec3* initial = nullptr);
// Solves x, y, z.
Solution SolveToa3D(const RangeObservation* obs, int n, const SolverOptions& options,
                    const Vec3* initial = nullptr);

}  // namespace rtls::core
