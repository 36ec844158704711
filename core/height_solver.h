// TOA positioning when every anchor hangs at about one height (ceiling, rack tops): x, y and the
// tag's height, on the tags' side of the anchors' plane.
//   model:  d_i = |p - a_i| + n_i,  n_i ~ N(0, sigma_i^2);  optional prior z ~ N(z0, s0^2)
// With the anchors in one plane z = h the ranges are the same for p and its mirror image 2h - z:
// only |z - h| is observable, through d_i^2 = r_i^2 + (z - h)^2 (r_i horizontal). The side is
// given (tags below the anchors unless the site says `tags_above_anchors`), so the solution is
// unique. Its height is less certain than x, y: dd_i/dz = (z - h) / d_i is small when the tag is
// far from the anchors or near their plane; the covariance (J^T W J + prior)^-1 says how much.
//
// Linear start: with every anchor at the plane's height h, |p - a_i|^2 = d_i^2 is linear in
// (x, y, R = x^2 + y^2 + (z - h)^2): -2 a_ix x - 2 a_iy y + R = d_i^2 - a_ix^2 - a_iy^2; then
// (z - h)^2 = R - x^2 - y^2 (when that is not positive, the prior's z, else 0.5 m off the plane).
// Gauss-Newton on (x, y, z) with the anchors' real heights from that start and from the prior's
// height; an iterate that crosses the plane is reflected back; the lower cost wins.
// Robust: when the all-anchor fit fails the chi-square 99 % test (or a residual exceeds
// outlier_sigma sigmas) and there are 5 or more anchors, the fits without one anchor are tried and
// the consistent one of least cost is kept (NLOS lengthens ranges: a dropped range must not be
// more than outlier_sigma sigmas short of the fit). No heap allocation.
#pragma once

#include "core/solution.h"
#include "core/toa_solver.h"

namespace rtls::core {

struct HeightSolverOptions {
  bool tags_above = false;        // tags above the anchors' plane (anchors on the floor)
  double prior_z = 1.0;           // m: the prior's height (the site's tag_height)
  double prior_sigma = 0.0;       // m: the prior's sigma; 0: no prior
  double max_plane_spread = 0.5;  // m: anchors spread more than this in z are not "one height"
};

// True when `anchors` (n >= 4) hang at about one height (spread in z at most max_plane_spread)
// and are not collinear in x, y: the geometry SolveToaHeight needs. `plane_z` (optional) gets the
// anchors' mean height.
bool AnchorsAtOneHeight(const Vec3* anchors, int n, double max_plane_spread,
                        double* plane_z = nullptr);

// Solves x, y, z with the anchors at about one height (see above). `initial` (optional) is a
// first guess (the tracker's prediction), tried besides the linear start. Needs n >= 4 anchors.
// Solution::cov is the full 3x3 covariance.
Solution SolveToaHeight(const RangeObservation* obs, int n, const SolverOptions& options,
                        const HeightSolverOptions& height, const Vec3* initial = nullptr);

// The Cramer-Rao bound of the height at p (m, 1-sigma) from ranges of sigma `sigma` to `anchors`
// (no prior): sqrt([(J^T J)^-1]_zz) sigma. Infinite where the information matrix is singular.
double HeightCrb(const Vec3* anchors, int n, const Vec3& p, double sigma);

}  // namespace rtls::core
