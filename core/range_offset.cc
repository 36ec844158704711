#include "core/range_offset.h"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

namespace rtls::core {

void RangeOffset::Sums::Add(const Vec3& u, double r, double w) {
  a += w * u * u.transpose();
  c += w * u;
  ur += w * r * u;
  sum_w += w;
  sum_wr += w * r;
  ++used;
}

void RangeOffset::Solve(const Sums& sums, int dims) {
  // b needs one range beyond the position's unknowns.
  if (sums.used <= dims + 1) return;
  Mat3 a = sums.a;
  if (dims == 2) a(2, 2) = 1.0;  // z is not an unknown (c.z() = ur.z() = 0)
  const Eigen::LDLT<Mat3> ldlt(a);
  if (ldlt.info() != Eigen::Success) return;
  const double s = sums.sum_w - sums.c.dot(ldlt.solve(sums.c));
  if (!(s >= options_.min_observability * sums.sum_w)) return;
  const double correction = (sums.sum_wr - sums.c.dot(ldlt.solve(sums.ur))) / s;
  if (!std::isfinite(correction)) return;
  // This fit's own offset: its ranges were corrected by value().
  const double fit = std::clamp(value() + correction, -options_.max_offset, options_.max_offset);
  const double fading = 1.0 - 1.0 / std::max(options_.memory, 1.0);
  information_ = fading * information_ + s;
  const double gain = s / information_;
  mean_ += gain * (fit - mean_);
  mean_sq_ += gain * (fit * fit - mean_sq_);
  const double variance = std::max(mean_sq_ - mean_ * mean_, 0.0);
  // Shrunk towards zero by the fits' own scatter: an offset that does not stand out of one
  // epoch's noise is more likely the anchors' own errors (or z) than the tag's delay.
  const double m2 = mean_ * mean_;
  b_ = m2 > 0.0 ? mean_ * std::max(0.0, 1.0 - variance / m2) : 0.0;
  ++samples_;
}

namespace {

// The range's Jacobian d|p - a|/dp (z zeroed in 2D) and its length; false at the anchor.
bool Direction(const Vec3& pos, const Vec3& anchor, int dims, Vec3* u, double* dist) {
  const Vec3 diff = pos - anchor;
  *dist = diff.norm();
  if (!(*dist > 1e-6)) return false;
  *u = diff / *dist;
  if (dims == 2) u->z() = 0.0;
  return true;
}

}  // namespace

void RangeOffset::ObserveFit(const RangeObservation* obs, int n, std::uint32_t rejected,
                             const Vec3& pos, int dims) {
  if (obs == nullptr || n <= 0 || !pos.allFinite() || (dims != 2 && dims != 3)) return;
  Sums sums;
  for (int i = 0; i < n && i < 32; ++i) {
    if (((rejected >> i) & 1u) != 0) continue;
    Vec3 u;
    double dist = 0.0;
    const double sigma = EffectiveSigma(obs[i]);
    if (!(sigma > 0.0) || !std::isfinite(obs[i].range)) continue;
    if (!Direction(pos, obs[i].anchor, dims, &u, &dist)) continue;
    sums.Add(u, obs[i].range - dist, 1.0 / (sigma * sigma));
  }
  Solve(sums, dims);
}

}  // namespace rtls::core
