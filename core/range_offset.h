// A tag's common range offset: the part of its TWR range error that every anchor's range carries
// alike (the tag's antenna delay as it comes uncalibrated, a uniform channel delay), learned online
// from the ranges' own redundancy, so that the ranges reach the solver and the tracker without it.
//
//   model   d_i = |p - a_i| + b + n_i, b common to the tag's ranges (site anchor biases removed)
//   epochs  from a fit of the epoch's ranges (already corrected by the current estimate) at p, with
//           residuals r_i and Jacobians u_i = d|p - a_i|/dp (weights w_i = 1 / sigma_i^2):
//             the joint least squares in (p, b) corrects b by
//             db = (sum w r - c^T A^-1 sum w u r) / s,  A = sum w u u^T, c = sum w u,
//             s = sum w - c^T A^-1 c (b's information once p is free)
//           Each fit gives its own offset value() + db; their information-weighted running mean m
//           (forgetting, effective memory `memory` fits) and scatter v make the estimate
//           m max(0, 1 - v / m^2): shrunk by the fits' own scatter, so an offset must stand out
//           of a single epoch's noise to be used (on inrol-3d-twr, anchors on two levels, the
//           joint fit sees -0.04 m where the true common offset is ~0: the anchors' own
//           correlated errors leak into b through z; unshrunk it cost 0.147 -> 0.183 m in 3D).
//           s / sum w is how well the geometry separates b from p: ~0 with the tag outside the
//           anchors (b then moves the fix radially); such epochs teach nothing and are skipped.
//   ranges  a tag that ranges one anchor at a time has no epoch fit and keeps its offset: a
//           running mean of the track's innovations (and a joint fit of 0.25 s of them) was
//           tried and drifted by -0.04 m on inrol-3d-twr, whose true common offset is ~0
//           (docs/accuracy-real.md).
//
// The estimate stays within +-max_offset. No allocation; not thread safe (one per tag, one owner).
#pragma once

#include <cstdint>

#include "core/toa_solver.h"
#include "core/types.h"

namespace rtls::core {

struct RangeOffsetOptions {
  double memory = 400.0;    // epochs' fits the estimate remembers (its effective memory)
  double max_offset = 0.5;  // m: the estimate stays within +-max_offset
  // Epochs whose geometry leaves b less than this share of its information (s / sum w) are skipped.
  double min_observability = 0.2;
};

class RangeOffset {
 public:
  explicit RangeOffset(const RangeOffsetOptions& options = {}) : options_(options) {}

  double value() const { return b_; }  // m, to subtract from the tag's ranges
  int samples() const { return samples_; }

  // An epoch's fit: its ranges (corrected by value()), the observations it rejected (bit i), the
  // fitted position and its dimension (2: x, y at pos.z(); 3: x, y, z).
  void ObserveFit(const RangeObservation* obs, int n, std::uint32_t rejected, const Vec3& pos,
                  int dims);

 private:
  // Weighted sums of a joint (p, b) least-squares correction (the header's A, c, ...).
  struct Sums {
    Mat3 a = Mat3::Zero();
    Vec3 c = Vec3::Zero();
    Vec3 ur = Vec3::Zero();
    double sum_w = 0.0;
    double sum_wr = 0.0;
    int used = 0;
    void Add(const Vec3& u, double r, double w);
  };
  void Solve(const Sums& sums, int dims);

  RangeOffsetOptions options_;
  double b_ = 0.0;            // the estimate (shrunk mean)
  double mean_ = 0.0;         // information-weighted running mean of the fits' offsets
  double mean_sq_ = 0.0;      // ... and of their squares
  double information_ = 0.0;  // faded sum of the fits' s
  int samples_ = 0;           // fits applied
};

}  // namespace rtls::core
