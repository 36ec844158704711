// Lane-aware tracking for AGVs: a soft constraint to the centre line of the aisle the vehicle
// drives along. It generalises the greenhouse paper's heading-line projection (Lin et al. 2018, eq.
// 11-13: each new fix projected onto the line through the previous position along the heading) from
// a line re-drawn at every step to the site's surveyed aisle centre lines, and from a hard
// projection to a pseudo-measurement with its own sigma:
//
//   lateral offset     0 = n . (p - c) + e,  e ~ N(0, lateral_sigma^2)
//   lateral velocity   0 = n . v + e,        e ~ N(0, lateral_velocity_sigma^2)   (optional)
//
// with c the closest point of the centre line and n its unit left normal. The constraint is applied
// only while the track is confidently in the aisle: inside its width, moving faster than min_speed
// with the heading within max_heading_error of the lane's axis, farther than end_margin from a turn
// or an end of the centre line, and on the same aisle segment for stable_updates calls in a row;
// the pseudo-measurement itself is NIS-gated, so a vehicle driving off-centre on purpose is not
// dragged. Anywhere else it is released. It never pulls a tag onto a lane it is not within.
//
// Holds a pointer to the Site, which must outlive it. No allocation per call. Not thread safe.
#pragma once

#include "core/site.h"
#include "core/tracker.h"

namespace rtls::core {

struct LaneOptions {
  double lateral_sigma = 0.0;    // m; 0: width * width_fraction of the matched aisle
  double width_fraction = 0.25;  // sigma as a share of the aisle's width when lateral_sigma is 0
  double lateral_velocity_sigma = 0.0;  // m/s of the lateral-velocity pseudo-measurement; 0: off
  double max_heading_error = 0.35;      // rad (20 degrees) between the heading and the lane's axis
  double min_speed = 0.2;               // m/s: below this the heading says nothing; released
  double end_margin = 1.0;  // m from a turn or an end of the centre line where it is released
  int stable_updates = 3;   // consecutive calls on the same segment before it applies
  double gate = 6.63;       // NIS gate of the pseudo-measurement: chi-square(1) 99 %
};

enum class LaneState {
  kReleased,     // not in an aisle, or at a turn/end, or heading not aligned, or too slow
  kCandidate,    // in an aisle, not yet for stable_updates calls
  kConstrained,  // the constraint was applied
  kGated,        // in the aisle, but the pseudo-measurement disagreed with the track (off-centre)
};
const char* LaneStateName(LaneState state);

struct LaneStep {
  LaneState state = LaneState::kReleased;
  int aisle = -1;  // index into site.aisles of the matched lane, -1 when none
  int segment = -1;
  double lateral = 0.0;  // m, the track's signed offset from the centre line before the constraint
};

class LaneConstraint {
 public:
  explicit LaneConstraint(const Site* site, const LaneOptions& options = {});

  // Call after each accepted tracker update at time t (== tracker->time()). Applies the constraint
  // to `tracker` when the conditions hold; the returned step says what happened.
  LaneStep Apply(double t, Tracker* tracker);
  // Forgets the lane association (e.g. when the track restarts).
  void Reset();

  const LaneOptions& options() const { return options_; }

 private:
  const Site* site_;
  LaneOptions options_;
  int aisle_ = -1;
  int segment_ = -1;
  int stable_count_ = 0;
};

}  // namespace rtls::core
