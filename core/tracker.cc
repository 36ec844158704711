#include "core/tracker.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>

namespace rtls::core {

const char* TrackUpdateName(TrackUpdate update) {
  switch (update) {
    case TrackUpdate::kAccepted:
      return "accepted";
    case TrackUpdate::kInitialized:
      return "initialized";
    case TrackUpdate::kGated:
      return "gated";
    case TrackUpdate::kImplausibleSpeed:
      return "implausible_speed";
    case TrackUpdate::kNotInitialized:
      return "not_initialized";
    case TrackUpdate::kOutOfOrder:
      return "out_of_order";
    case TrackUpdate::kInvalid:
      return "invalid";
  }
  return "unknown";
}

namespace {

template <typename M>
bool AllFinite(const M& m) {
  return m.allFinite();
}

// Largest eigenvalue of a small symmetric matrix (fixed size: no allocation).
template <int kN>
double LargestEigenvalue(const Eigen::Matrix<double, kN, kN>& m) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, kN, kN>> es(m, Eigen::EigenvaluesOnly);
  return es.eigenvalues()(kN - 1);
}

}  // namespace

template <int kDim>
KalmanTracker<kDim>::KalmanTracker(const TrackerOptions& options) : options_(options) {}

template <int kDim>
typename KalmanTracker<kDim>::Covariance KalmanTracker<kDim>::Transition(double dt) {
  Covariance f = Covariance::Identity();
  f.template topRightCorner<kDim, kDim>() = dt * Eigen::Matrix<double, kDim, kDim>::Identity();
  return f;
}

template <int kDim>
typename KalmanTracker<kDim>::Covariance KalmanTracker<kDim>::ProcessNoise(double dt,
                                                                           double accel_sigma) {
  // CWNA: the integral of F(s) G q G^T F(s)^T over one step, G = [0; I].
  const double q = accel_sigma * accel_sigma;
  const auto eye = Eigen::Matrix<double, kDim, kDim>::Identity();
  Covariance qm;
  qm.template topLeftCorner<kDim, kDim>() = (q * dt * dt * dt / 3.0) * eye;
  qm.template topRightCorner<kDim, kDim>() = (q * dt * dt / 2.0) * eye;
  qm.template bottomLeftCorner<kDim, kDim>() = (q * dt * dt / 2.0) * eye;
  qm.template bottomRightCorner<kDim, kDim>() = (q * dt) * eye;
  return qm;
}

template <int kDim>
bool KalmanTracker<kDim>::RangeModel(const State& x, const Vec3& anchor, double height,
                                     double* range,
                                     Eigen::Matrix<double, 1, kStateSize>* jacobian) {
  Vec3 p(0.0, 0.0, height);
  p.template head<kDim>() = x.template head<kDim>();
  const Vec3 diff = p - anchor;
  *range = diff.norm();
  if (*range < 1e-6) return false;
  jacobian->setZero();
  jacobian->template leftCols<kDim>() = (diff.template head<kDim>() / *range).transpose();
  return true;
}

template <int kDim>
void KalmanTracker<kDim>::Reset() {
  x_.setZero();
  p_.setZero();
  t_ = 0.0;
  initialized_ = false;
  lost_ = false;
  t_last_update_ = 0.0;
  consecutive_rejected_ = 0;
  last_nis_ = 0.0;
  last_nis_dof_ = 0;
  faded_nis_ = 1.0;
  manoeuvring_ = false;
  restarts_ = 0;
}

template <int kDim>
void KalmanTracker<kDim>::Initialize(double t, const Position& pos, const PositionCovariance& cov) {
  if (initialized_) ++restarts_;
  x_.setZero();
  x_.template head<kDim>() = pos;
  p_.setZero();
  p_.template topLeftCorner<kDim, kDim>() = cov;
  const double sv = options_.init_velocity_sigma;
  p_.template bottomRightCorner<kDim, kDim>() =
      (sv * sv) * Eigen::Matrix<double, kDim, kDim>::Identity();
  t_ = t;
  initialized_ = true;
  lost_ = false;
  faded_nis_ = 1.0;
  manoeuvring_ = false;
  MarkAccepted(t);
}

template <int kDim>
void KalmanTracker<kDim>::MarkAccepted(double t) {
  t_last_update_ = t;
  anchor_pos_ = x_.template head<kDim>();
  anchor_cov_ = p_.template topLeftCorner<kDim, kDim>();
  consecutive_rejected_ = 0;
}

template <int kDim>
bool KalmanTracker<kDim>::CovarianceBlownUp() const {
  const double limit = options_.max_position_sigma * options_.max_position_sigma;
  const PositionCovariance pp = p_.template topLeftCorner<kDim, kDim>();
  // The trace bounds the largest eigenvalue from above: skip the eigen solve in the common case.
  if (pp.trace() <= limit) return false;
  return LargestEigenvalue<kDim>(pp) > limit;
}

template <int kDim>
void KalmanTracker<kDim>::Predict(double t) {
  if (!initialized_ || lost_ || !(t > t_)) return;
  const double dt = t - t_;
  const double sigma = manoeuvring_ ? options_.manoeuvre_accel_sigma : options_.accel_sigma;
  const Covariance f = Transition(dt);
  x_ = f * x_;
  p_ = f * p_ * f.transpose() + ProcessNoise(dt, sigma);
  t_ = t;
  if (t - t_last_update_ > options_.max_gap || CovarianceBlownUp()) lost_ = true;
}

template <int kDim>
template <int kM>
bool KalmanTracker<kDim>::Correct(const Eigen::Matrix<double, kM, 1>& innovation,
                                  const Eigen::Matrix<double, kM, kStateSize>& h,
                                  const Eigen::Matrix<double, kM, kM>& r, double gate, bool allowed,
                                  double* nis, bool* gated) {
  using MatM = Eigen::Matrix<double, kM, kM>;
  const Eigen::Matrix<double, kStateSize, kM> pht = p_ * h.transpose();
  const MatM s = h * pht + r;
  const Eigen::LLT<MatM> llt(s);
  if (llt.info() != Eigen::Success) return false;
  *nis = innovation.dot(llt.solve(innovation));
  *gated = !(*nis <= gate);  // a NaN NIS is gated too
  if (*gated || !allowed) return true;
  // K = P H^T S^-1, then the Joseph form keeps P symmetric positive definite under rounding.
  const Eigen::Matrix<double, kStateSize, kM> k = llt.solve(pht.transpose()).transpose();
  x_ += k * innovation;
  const Covariance i_kh = Covariance::Identity() - k * h;
  p_ = i_kh * p_ * i_kh.transpose() + k * r * k.transpose();
  p_ = 0.5 * (p_ + p_.transpose()).eval();
  // A vehicle faster than max_speed is not plausible: cap the velocity state (rarely active).
  const double speed = x_.template tail<kDim>().norm();
  if (speed > options_.max_speed && speed > 0.0) {
    x_.template tail<kDim>() *= options_.max_speed / speed;
  }
  return true;
}

template <int kDim>
void KalmanTracker<kDim>::FeedManoeuvreDetector(double nis, int dof, double gate) {
  if (!options_.adaptive) return;
  // A gated update still says "the model does not fit": count it, capped at the gate.
  const double normalised = std::min(nis, gate) / dof;
  faded_nis_ = options_.nis_fading * faded_nis_ + (1.0 - options_.nis_fading) * normalised;
  if (!manoeuvring_ && faded_nis_ > options_.manoeuvre_enter) manoeuvring_ = true;
  if (manoeuvring_ && faded_nis_ < options_.manoeuvre_exit) manoeuvring_ = false;
}

template <int kDim>
TrackUpdate KalmanTracker<kDim>::UpdateFix(double t, const Vec3& pos, const Mat3& cov) {
  const Position z = pos.template head<kDim>();
  const PositionCovariance r = cov.template topLeftCorner<kDim, kDim>();
  if (!std::isfinite(t) || !AllFinite(z) || !AllFinite(r)) return TrackUpdate::kInvalid;
  if (Eigen::LLT<PositionCovariance>(r).info() != Eigen::Success) return TrackUpdate::kInvalid;
  if (initialized_ && !lost_ && t < t_) return TrackUpdate::kOutOfOrder;

  if (!initialized_ || lost_) {
    Initialize(t, z, r);
    return TrackUpdate::kInitialized;
  }
  Predict(t);
  if (lost_) {
    Initialize(t, z, r);
    return TrackUpdate::kInitialized;
  }

  auto refuse = [&](TrackUpdate why) {
    if (++consecutive_rejected_ >= options_.max_consecutive_rejected) {
      Initialize(t, z, r);
      return TrackUpdate::kInitialized;
    }
    return why;
  };

  // Speed check from the last accepted update: the distance beyond 3 sigma of the then position and
  // of the fix must be coverable at max_speed.
  bool speed_ok = true;
  const double dt_anchor = t - t_last_update_;
  if (dt_anchor > 1e-6) {
    const double dist = (z - anchor_pos_).norm();
    const double sigma = std::sqrt(std::max(0.0, LargestEigenvalue<kDim>(anchor_cov_ + r)));
    speed_ok = dist - 3.0 * sigma <= options_.max_speed * dt_anchor;
  }

  Eigen::Matrix<double, kDim, kStateSize> h = Eigen::Matrix<double, kDim, kStateSize>::Zero();
  h.template leftCols<kDim>().setIdentity();
  const Position innovation = z - x_.template head<kDim>();
  const double gate = kDim == 2 ? options_.fix_gate : options_.fix_gate_3d;
  double nis = 0.0;
  bool gated = false;
  if (!Correct<kDim>(innovation, h, r, gate, speed_ok, &nis, &gated)) return TrackUpdate::kInvalid;
  last_nis_ = nis;
  last_nis_dof_ = kDim;
  FeedManoeuvreDetector(nis, kDim, gate);
  if (gated) return refuse(TrackUpdate::kGated);
  if (!speed_ok) return refuse(TrackUpdate::kImplausibleSpeed);
  MarkAccepted(t);
  return TrackUpdate::kAccepted;
}

template <int kDim>
TrackUpdate KalmanTracker<kDim>::UpdateRange(double t, const Vec3& anchor, double range,
                                             double sigma) {
  if (!std::isfinite(t) || !AllFinite(anchor) || !std::isfinite(range) || !std::isfinite(sigma) ||
      !(sigma > 0.0)) {
    return TrackUpdate::kInvalid;
  }
  if (!initialized_ || lost_) return TrackUpdate::kNotInitialized;
  if (t < t_) return TrackUpdate::kOutOfOrder;
  Predict(t);
  if (lost_) return TrackUpdate::kNotInitialized;

  double predicted = 0.0;
  Eigen::Matrix<double, 1, kStateSize> h;
  // At the anchor itself the direction is undefined: nothing to learn from this range.
  if (!RangeModel(x_, anchor, options_.height, &predicted, &h)) return TrackUpdate::kInvalid;
  Eigen::Matrix<double, 1, 1> innovation;
  innovation(0) = range - predicted;
  Eigen::Matrix<double, 1, 1> r;
  r(0) = sigma * sigma;
  double gate = options_.range_gate;
  double nis = 0.0;
  if (options_.range_huber > 0.0) {
    // Huber: beyond k sigmas of its innovation's spread a range counts with weight k / e, i.e.
    // S / w = S e / k, its influence growing as sqrt(e) rather than e (a long NLOS range that
    // passes the gate pulls the track less). The gate still judges the unweighted NIS.
    const double hph = (h * p_ * h.transpose())(0);
    const double s = hph + r(0);
    if (!(s > 0.0)) return TrackUpdate::kInvalid;
    const double e = std::abs(innovation(0)) / std::sqrt(s);
    const double k = options_.range_huber;
    if (!(e * e <= gate)) {
      last_nis_ = e * e;
      last_nis_dof_ = 1;
      FeedManoeuvreDetector(e * e, 1, options_.range_gate);
      return TrackUpdate::kGated;
    }
    if (e > k) {
      r(0) = s * e / k - hph;
      nis = e * e;
    }
    gate = std::numeric_limits<double>::infinity();
  }
  double weighted_nis = 0.0;
  bool gated = false;
  if (!Correct<1>(innovation, h, r, gate, true, &weighted_nis, &gated)) {
    return TrackUpdate::kInvalid;
  }
  if (nis == 0.0) nis = weighted_nis;
  last_nis_ = nis;
  last_nis_dof_ = 1;
  FeedManoeuvreDetector(nis, 1, options_.range_gate);
  // A gated range is one anchor's problem (NLOS), not the track's: it does not count towards a
  // restart.
  if (gated) return TrackUpdate::kGated;
  MarkAccepted(t);
  return TrackUpdate::kAccepted;
}

template <int kDim>
TrackUpdate KalmanTracker<kDim>::UpdateLinear(double t, const Position& n, const Position& m,
                                              double value, double sigma, double gate) {
  if (!std::isfinite(t) || !AllFinite(n) || !AllFinite(m) || !std::isfinite(value) ||
      !(sigma > 0.0) || !std::isfinite(sigma)) {
    return TrackUpdate::kInvalid;
  }
  if (!initialized_ || lost_) return TrackUpdate::kNotInitialized;
  if (t < t_) return TrackUpdate::kOutOfOrder;
  Predict(t);
  if (lost_) return TrackUpdate::kNotInitialized;
  Eigen::Matrix<double, 1, kStateSize> h;
  h.template leftCols<kDim>() = n.transpose();
  h.template rightCols<kDim>() = m.transpose();
  Eigen::Matrix<double, 1, 1> innovation;
  innovation(0) = value - (h * x_)(0);
  Eigen::Matrix<double, 1, 1> r;
  r(0) = sigma * sigma;
  double nis = 0.0;
  bool gated = false;
  if (!Correct<1>(innovation, h, r, gate, true, &nis, &gated)) return TrackUpdate::kInvalid;
  return gated ? TrackUpdate::kGated : TrackUpdate::kAccepted;
}

template <int kDim>
Vec3 KalmanTracker<kDim>::position() const {
  Vec3 p(0.0, 0.0, options_.height);
  p.template head<kDim>() = x_.template head<kDim>();
  return p;
}

template <int kDim>
Vec3 KalmanTracker<kDim>::velocity() const {
  Vec3 v = Vec3::Zero();
  v.template head<kDim>() = x_.template tail<kDim>();
  return v;
}

template <int kDim>
Mat3 KalmanTracker<kDim>::position_covariance() const {
  Mat3 c = Mat3::Zero();
  c.template topLeftCorner<kDim, kDim>() = p_.template topLeftCorner<kDim, kDim>();
  return c;
}

template <int kDim>
Vec3 KalmanTracker<kDim>::PositionAt(double t) const {
  Vec3 p = position();
  if (t > t_) p.template head<kDim>() += (t - t_) * x_.template tail<kDim>();
  return p;
}

template class KalmanTracker<2>;
template class KalmanTracker<3>;

}  // namespace rtls::core
