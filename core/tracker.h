// Kalman tracker of one moving tag (AGV, person): constant-velocity model with white-acceleration
// process noise, updated by single-epoch fixes (position + covariance) or directly by raw ranges.
//
//   state   x = [p, v] in the site frame, m and m/s (2D: x, y at a known height; 3D: x, y, z)
//   motion  p' = p + v dt, v' = v + w, w white acceleration of PSD q = accel_sigma^2:
//           Q(dt) = q [dt^3/3 I, dt^2/2 I; dt^2/2 I, dt I]   (Bar-Shalom's CWNA model)
//   fix     z = p + n, n ~ N(0, R) with R the fix's covariance
//   range   d = |p - a| + n, n ~ N(0, sigma^2); EKF with H = [(p - a)^T / |p - a|, 0]; optionally
//           Huber-weighted (range_huber): one anchor at a time has no epoch to vote outliers out
//
// Every update is gated on its normalised innovation squared (NIS, chi-square with the
// measurement's dimension as degrees of freedom); a fix that would need an implausible speed is
// refused. A track is lost after a gap without accepted updates or when its position covariance
// blows up, and restarts from the next fix; after several consecutive refused fixes it restarts
// from the latest one (the tag really moved, e.g. was carried). Optional adaptive noise raises q
// while the innovations say the vehicle manoeuvres (a faded mean of NIS / dof, with hysteresis).
//
// No clock: time t (s, any fixed origin, e.g. the UNIX epoch) comes in with every call and must not
// go backwards. No allocation after construction. Not thread safe (one tracker per tag, one owner).
#pragma once

#include <Eigen/Core>

#include "core/types.h"

namespace rtls::core {

struct TrackerOptions {
  double accel_sigma = 0.5;  // m/s^2: sqrt of the white-acceleration PSD in normal driving
  bool adaptive = false;     // raise the process noise while the innovations say "manoeuvre"
  double manoeuvre_accel_sigma = 3.0;  // m/s^2 used while manoeuvring
  double manoeuvre_enter = 3.0;  // faded mean NIS/dof above which the tracker switches to manoeuvre
  double manoeuvre_exit = 1.5;   // ... and below which it switches back
  double nis_fading = 0.6;       // weight of the past in the faded NIS mean (0.6: ~2.5 updates)
  double fix_gate = 13.82;       // NIS gate for a 2D fix: chi-square(2) 99.9 %
  double fix_gate_3d = 16.27;    // NIS gate for a 3D fix: chi-square(3) 99.9 %
  double range_gate = 10.83;     // NIS gate for one range: chi-square(1) 99.9 %
  // Huber threshold k (in sigmas of the innovation) for range updates: a range beyond it counts
  // with weight k / e; 0: plain Kalman update (inside the gate).
  double range_huber = 0.0;
  double max_gap = 2.0;  // s without an accepted update after which the track is lost
  // Refused fixes in a row after which the track restarts at the latest one.
  int max_consecutive_rejected = 5;
  double max_speed = 3.0;  // m/s: a fix needing more than this (beyond 3 sigma) is refused
  // m/s per axis: velocity uncertainty of a new track (its velocity starts at 0).
  double init_velocity_sigma = 1.0;
  // m: the track is lost when its largest position sigma exceeds this.
  double max_position_sigma = 3.0;
  double height = 1.0;  // m: z of a 2D track (the tag's height), used by range updates
};

// What one update did.
enum class TrackUpdate {
  kAccepted,          // the measurement updated the state
  kInitialized,       // the track (re)started from this fix
  kGated,             // NIS above the gate: ignored as an outlier
  kImplausibleSpeed,  // reaching the fix would need more than max_speed: ignored
  kNotInitialized,    // a range or constraint before any fix (or after the track was lost): ignored
  kOutOfOrder,        // t before the track's time: ignored
  kInvalid,           // non-finite input, or a covariance that is not positive definite
};
const char* TrackUpdateName(TrackUpdate update);
inline bool Applied(TrackUpdate u) {
  return u == TrackUpdate::kAccepted || u == TrackUpdate::kInitialized;
}

template <int kDim>
class KalmanTracker {
  static_assert(kDim == 2 || kDim == 3, "2D or 3D");

 public:
  static constexpr int kStateSize = 2 * kDim;
  using State = Eigen::Matrix<double, kStateSize, 1>;
  using Covariance = Eigen::Matrix<double, kStateSize, kStateSize>;
  using Position = Eigen::Matrix<double, kDim, 1>;
  using PositionCovariance = Eigen::Matrix<double, kDim, kDim>;

  explicit KalmanTracker(const TrackerOptions& options = {});

  // Moves the state to time t (no-op for t <= time()). Marks the track lost when t is more than
  // max_gap after the last accepted update. Updates call it themselves.
  void Predict(double t);

  // A fix: `pos` and `cov` in the site frame (3D types; a 2D tracker uses the x, y block).
  TrackUpdate UpdateFix(double t, const Vec3& pos, const Mat3& cov);
  // One raw range from an anchor at `anchor` (m), with its standard deviation (m). A range alone
  // cannot start a track.
  TrackUpdate UpdateRange(double t, const Vec3& anchor, double range, double sigma);
  // A scalar linear pseudo-measurement  value = n . p (position part) + m . v (velocity part), used
  // by the lane constraint (lateral offset, lateral velocity). Gated on `gate` (NIS, 1 dof); never
  // counts towards the refused-fix restart and does not feed the manoeuvre detector.
  TrackUpdate UpdateLinear(double t, const Position& n, const Position& m, double value,
                           double sigma, double gate);

  // Forgets everything: the next fix starts a new track.
  void Reset();

  bool initialized() const { return initialized_; }
  // Initialised and not lost (a gap or a blown-up covariance loses it).
  bool valid() const { return initialized_ && !lost_; }
  double time() const { return t_; }
  const State& state() const { return x_; }
  const Covariance& covariance() const { return p_; }
  // Position and velocity as 3D vectors (z = options.height, vz = 0 for a 2D track).
  Vec3 position() const;
  Vec3 velocity() const;
  // Position covariance as a 3x3 (z row/column 0 for a 2D track).
  Mat3 position_covariance() const;
  // Position extrapolated to t >= time() without changing the track (for display between updates).
  Vec3 PositionAt(double t) const;

  // NIS and degrees of freedom of the last fix or range update (gated ones included): for
  // consistency tests and the live statistics.
  double last_nis() const { return last_nis_; }
  int last_nis_dof() const { return last_nis_dof_; }
  double last_update_time() const { return t_last_update_; }
  bool manoeuvring() const { return manoeuvring_; }
  int restarts() const { return restarts_; }  // re-initialisations after the first start
  const TrackerOptions& options() const { return options_; }

  // The transition matrix F(dt) and process noise Q(dt) of the model at PSD q = sigma^2 (for the
  // smoother and the tests).
  static Covariance Transition(double dt);
  static Covariance ProcessNoise(double dt, double accel_sigma);
  // The range model h(x) = |p - a| (p's z = height for a 2D track) and its Jacobian dh/dx; false
  // when p is at the anchor (no direction).
  static bool RangeModel(const State& x, const Vec3& anchor, double height, double* range,
                         Eigen::Matrix<double, 1, kStateSize>* jacobian);

 private:
  void Initialize(double t, const Position& pos, const PositionCovariance& cov);
  // Kalman update with a measurement of dimension M; returns false (state unchanged) when S is not
  // positive definite. `allowed` false: compute the NIS and gate, but do not apply (a veto by the
  // speed check, which only speaks when the gate has passed).
  template <int kM>
  bool Correct(const Eigen::Matrix<double, kM, 1>& innovation,
               const Eigen::Matrix<double, kM, kStateSize>& h,
               const Eigen::Matrix<double, kM, kM>& r, double gate, bool allowed, double* nis,
               bool* gated);
  void MarkAccepted(double t);
  void FeedManoeuvreDetector(double nis, int dof, double gate);
  bool CovarianceBlownUp() const;

  TrackerOptions options_;
  State x_ = State::Zero();
  Covariance p_ = Covariance::Zero();
  double t_ = 0.0;
  bool initialized_ = false;
  bool lost_ = false;
  double t_last_update_ = 0.0;
  // Position and covariance at the last accepted update: the speed check measures from here.
  Position anchor_pos_ = Position::Zero();
  PositionCovariance anchor_cov_ = PositionCovariance::Zero();
  int consecutive_rejected_ = 0;
  double last_nis_ = 0.0;
  int last_nis_dof_ = 0;
  double faded_nis_ = 1.0;
  bool manoeuvring_ = false;
  int restarts_ = 0;
};

using Tracker = KalmanTracker<2>;    // the main case: x, y at the tag's known height
using Tracker3D = KalmanTracker<3>;  // tags solved in 3D

extern template class KalmanTracker<2>;
extern template class KalmanTracker<3>;

}  // namespace rtls::core
