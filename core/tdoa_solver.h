// TDOA positioning of one blink.
//   pairs:     dd_k = |p - b_k| - |p - a_k| + n_k
//   arrivals:  c * toa_i = |p - a_i| + c * t0 + n_i; differences to a reference anchor r give
//              dd_i = |p - a_i| - |p - a_r|, whose noise is correlated through the common reference
//              (covariance sigma^2 (I + 1 1^T)), which the weighted fit uses.
// Linear start: the second paper's eq. 5 form with R_r as an extra unknown, generalised to N anchors.
#pragma once

#include "core/solution.h"

namespace rtls::core {

struct ArrivalObservation {
  Vec3 anchor = Vec3::Zero();
  double toa = 0.0;     // s, common clock
  double sigma = 0.05;  // m, equivalent range sigma of one arrival (c * timing sigma)
};

struct PairObservation {
  Vec3 a = Vec3::Zero();
  Vec3 b = Vec3::Zero();
  double dd = 0.0;      // m, |p - b| - |p - a|
  double sigma = 0.05;  // m
};

// Chooses the reference (the earliest arrival) and solves. Bits of Solution::rejected index `obs`.
Solution SolveTdoaArrivals2D(const ArrivalObservation* obs, int n, double height,
                             const SolverOptions& options, const Vec3* initial = nullptr);
Solution SolveTdoaArrivals3D(const ArrivalObservation* obs, int n, const SolverOptions& options,
                             const Vec3* initial = nullptr);
// Independent pairs. Bits of Solution::rejected index `obs`.
Solution SolveTdoaPairs2D(const PairObservation* obs, int n, double height,
                          const SolverOptions& options, const Vec3* initial = nullptr);
Solution SolveTdoaPairs3D(const PairObservation* obs, int n, const SolverOptions& options,
                          const Vec3* initial = nullptr);

}  // namespace rtls::core
