// Smoothed tracks for history export: a Rauch-Tung-Striebel smoother over one tag's stored fixes.
// The forward pass is the live Tracker itself (same model, gating, speed check and restarts), so
// the smoothed history agrees with what the live track accepted; the backward pass is
//   C_k   = P_k|k F_k^T P_k+1|k^-1
//   x_k|N = x_k|k + C_k (x_k+1|N - x_k+1|k),   P_k|N = P_k|k + C_k (P_k+1|N - P_k+1|k) C_k^T
// run separately over each stretch between restarts (a gap or a divergence breaks the chain).
// Batch, allocates its result; not for the hot path.
#pragma once

#include <vector>

#include "core/tracker.h"
#include "core/types.h"

namespace rtls::core {

// One stored fix of a tag, in time order.
struct TrackPoint {
  double t = 0.0;           // s
  Vec3 pos = Vec3::Zero();  // site frame, m
  Mat3 cov = Mat3::Zero();  // m^2 (a 2D smoother uses the x, y block)
};

struct SmoothedPoint {
  double t = 0.0;
  Vec3 pos = Vec3::Zero();       // smoothed position (2D: z is options.tracker.height)
  Vec3 vel = Vec3::Zero();       // smoothed velocity, m/s
  Mat3 cov = Mat3::Zero();       // smoothed position covariance (2D: z row/column 0)
  Vec3 filtered = Vec3::Zero();  // the forward (live) filter's position at t, for comparison
  bool used = false;   // false: the fix was gated, out of order or invalid (pos still smoothed
                       // where the track was alive at t)
  bool valid = false;  // false: no track at t (an invalid or out-of-order point); pos is the fix
  int segment = 0;     // stretch between restarts, counting from 0
};

struct SmootherOptions {
  TrackerOptions tracker;  // the forward filter's settings (use the live tracker's)
  bool three_d = false;    // smooth x, y, z (Tracker3D) instead of x, y at tracker.height
};

// One output per input point, in the same order. `points` must be sorted by t; a point earlier than
// its predecessor is reported with valid = false.
std::vector<SmoothedPoint> SmoothTrack(const std::vector<TrackPoint>& points,
                                       const SmootherOptions& options = {});

}  // namespace rtls::core
