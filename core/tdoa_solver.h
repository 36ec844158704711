// TDOA positioning of one blink.
//   pairs:     dd_k = |p - b_k| - |p - a_k| + n_k,            n_k ~ N(0, C), C from the anchors
//   named arrivals:  c * toa_i = |p - a_i| + c * t0 + n_i,          n_i ~ N(0, sigma_i^2),
//   independent
// Differences of arrivals to a reference anchor r, dd_i = |p - a_i| - |p - a_r|, have the
// correlated covariance diag(s_i^2) + s_r^2 1 1^T (sigma^2 (I + 1 1^T) for equal sigmas). Rather
// than whitening the differences (Sherman-Morrison), the arrivals solver keeps the emission time t0
// as a nuisance unknown: the two are the same estimator (the differencing matrix M annihilates 1,
// and M^T (M D M^T)^-1 M = D^-1 - D^-1 1 1^T D^-1 / 1^T D^-1 1, the projection that profiles t0
// out), so the fix and its covariance agree, while the weights stay diagonal, per arrival, which is
// what robust losses and outlier rejection need: an NLOS delay is a property of one arrival, and
// one on the reference would corrupt every difference. tdoa_solver_test checks the equivalence.
//
// Linear start: the second paper's eq. 5, R_i1^2 + 2 R_i1 R_1 = K_i - 2 x_i1 x - 2 y_i1 y - K_1,
// with R_r (the reference: the earliest arrival) as an extra unknown, generalised to N weighted
// anchors and to 3D distances (a 2D solve moves the known z offset into the K terms). Both the
// free-R_r solution and the spherical-intersection roots (R_r = |p - a_r| imposed) are tried; the
// one with the lower arrival cost starts Levenberg-Marquardt (fixed-size normal equations, no heap
// allocation). Covariance: the position block of (J^T W J)^-1 at the solution, W from the a-priori
// sigmas (and the robust loss's final IRLS weights).
//
// Minimum observations: arrivals 3 (2D) / 4 (3D); pairs 2 (2D) / 3 (3D). Fewer: kTooFewAnchors.
// Collinear (2D) / coplanar (3D) anchors without an `initial`: kDegenerateGeometry. Never NaN.
// Pairs that share an anchor share its noise: C = D V D^T with D the pair-anchor incidence matrix
// (+1 at b, -1 at a) and V the anchors' variances (each the mean s_k^2 / 2 of its pairs; C is then
// scaled so that its diagonal is exactly s_k^2). A common reference gives sigma^2 (I + 1 1^T), a
// chain a tridiagonal C; pairs sharing no anchor stay independent. The pairs are whitened with it
// (Cholesky of the used pairs' block), which makes pairs to a common reference the arrivals'
// estimator. Anchors are matched by exact position.
// Outlier rejection (SolverOptions.rejection): core/robust_estimator.h, shared with the TOA solver
// (evidence first; one consistency rule; enumeration of subsets with screened starts, or seeded
// RANSAC; kAuto enumerates while that takes <= 256 subsets). It works on observations: arrivals (so
// an NLOS reference is dropped like any other and the reference re-chosen; arrivals are delay-only)
// or pairs. RANSAC samples minimum + 1 observations (seeded by SolverOptions.seed and n), each
// refined. At least one observation beyond the minimum is kept (arrivals: 4 in 2D, 5 in 3D; pairs:
// 3 in 2D, 4 in 3D).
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

// One arrival's residual rho - (|p - a| + b), rho = c (toa - toa_ref) and b = c (t0 - toa_ref) in
// m, with the model's derivative d(|p - a| + b) / d(x, y, z, b) in `jac` (may be null). The
// solvers' own rows; exposed so that tests check them against numeric derivatives.
double TdoaArrivalResidual(const Vec3& anchor, double rho, const Vec3& p, double b,
                           Eigen::Vector4d* jac);
// One pair's residual dd - (|p - b| - |p - a|), with d(|p - b| - |p - a|) / d(x, y, z) in `jac`.
double TdoaPairResidual(const PairObservation& obs, const Vec3& p, Vec3* jac);

// Chooses the reference (the earliest arrival) and solves. Bits of Solution::rejected index `obs`.
// Arrival times are differenced in seconds before scaling by c, so a large common clock offset
// costs no precision beyond the input's own.
Solution SolveTdoaArrivals2D(const ArrivalObservation* obs, int n, double height,
                             const SolverOptions& options, const Vec3* initial = nullptr);
Solution SolveTdoaArrivals3D(const ArrivalObservation* obs, int n, const SolverOptions& options,
                             const Vec3* initial = nullptr);
// Pairs (correlated where they share anchors, see above). Bits of Solution::rejected index `obs`.
// The linear start chains the pairs into pseudo-arrivals over the anchors they connect (anchors are
// matched by exact position).
Solution SolveTdoaPairs2D(const PairObservation* obs, int n, double height,
                          const SolverOptions& options, const Vec3* initial = nullptr);
Solution SolveTdoaPairs3D(const PairObservation* obs, int n, const SolverOptions& options,
                          const Vec3* initial = nullptr);

}  // namespace rtls::core
