#include "core/smoother.h"

#include <Eigen/Cholesky>

namespace rtls::core {
namespace {

template <int kDim>
std::vector<SmoothedPoint> Smooth(const std::vector<TrackPoint>& points,
                                  const TrackerOptions& tracker_options) {
  using Filter = KalmanTracker<kDim>;
  using State = typename Filter::State;
  using Covariance = typename Filter::Covariance;
  struct Step {
    State x_pred, x_filt;
    Covariance p_pred, p_filt;
    bool chained = false;  // x_pred/p_pred come from the previous chained step of the same segment
    bool alive = false;    // a track existed at this point
  };

  const size_t n = points.size();
  std::vector<SmoothedPoint> out(n);
  std::vector<Step> steps(n);
  Filter filter(tracker_options);
  int segment = -1;
  int prev_alive = -1;  // index of the previous step with a live track in the current segment

  for (size_t i = 0; i < n; ++i) {
    const TrackPoint& pt = points[i];
    SmoothedPoint& o = out[i];
    Step& s = steps[i];
    o.t = pt.t;
    o.pos = pt.pos;
    const bool was_valid = filter.valid();
    if (was_valid) {
      filter.Predict(pt.t);
      s.x_pred = filter.state();
      s.p_pred = filter.covariance();
    }
    const bool survived_predict = was_valid && filter.valid();
    const TrackUpdate u = filter.UpdateFix(pt.t, pt.pos, pt.cov);
    if (u == TrackUpdate::kInvalid || u == TrackUpdate::kOutOfOrder) {
      // Nothing at this point's time: the fix stands as given, outside the chain.
      o.filtered = pt.pos;
      continue;
    }
    if (u == TrackUpdate::kInitialized) {
      ++segment;
      prev_alive = -1;
    } else {
      s.chained = survived_predict && prev_alive >= 0;
    }
    s.alive = true;
    s.x_filt = filter.state();
    s.p_filt = filter.covariance();
    o.used = Applied(u);
    o.valid = true;
    o.segment = segment;
    o.filtered = filter.position();
    prev_alive = static_cast<int>(i);
  }

  // Backward pass: x_s/p_s hold the smoothed state of the next alive step of the same chain.
  State x_s = State::Zero();
  Covariance p_s = Covariance::Zero();
  int next = -1;  // the later step (k+1) in the chain, or -1
  for (size_t r = n; r-- > 0;) {
    Step& s = steps[r];
    if (!s.alive) continue;
    State xk = s.x_filt;
    Covariance pk = s.p_filt;
    if (next >= 0 && steps[static_cast<size_t>(next)].chained) {
      const Step& s1 = steps[static_cast<size_t>(next)];
      const double dt = points[static_cast<size_t>(next)].t - points[r].t;
      const Covariance f = Filter::Transition(dt);
      // C = P_f F^T P_p^-1 = (P_p^-1 F P_f)^T, both covariances symmetric.
      const Eigen::LDLT<Covariance> ldlt(s1.p_pred);
      if (ldlt.info() == Eigen::Success) {
        const Covariance c = ldlt.solve(f * s.p_filt).transpose();
        xk = s.x_filt + c * (x_s - s1.x_pred);
        pk = s.p_filt + c * (p_s - s1.p_pred) * c.transpose();
        pk = 0.5 * (pk + pk.transpose()).eval();
      }
    }
    x_s = xk;
    p_s = pk;
    next = static_cast<int>(r);
    SmoothedPoint& o = out[r];
    o.pos = Vec3(0.0, 0.0, tracker_options.height);
    o.pos.template head<kDim>() = xk.template head<kDim>();
    o.vel = Vec3::Zero();
    o.vel.template head<kDim>() = xk.template tail<kDim>();
    o.cov = Mat3::Zero();
    o.cov.template topLeftCorner<kDim, kDim>() = pk.template topLeftCorner<kDim, kDim>();
  }
  return out;
}

}  // namespace

std::vector<SmoothedPoint> SmoothTrack(const std::vector<TrackPoint>& points,
                                       const SmootherOptions& options) {
  return options.three_d ? Smooth<3>(points, options.tracker) : Smooth<2>(points, options.tracker);
}

}  // namespace rtls::core
