#include "core/lane_constraint.h"

#include <cmath>

#include "core/site_geometry.h"

namespace rtls::core {

const char* LaneStateName(LaneState state) {
  switch (state) {
    case LaneState::kReleased:
      return "released";
    case LaneState::kCandidate:
      return "candidate";
    case LaneState::kConstrained:
      return "constrained";
    case LaneState::kGated:
      return "gated";
  }
  return "unknown";
}

LaneConstraint::LaneConstraint(const Site* site, const LaneOptions& options)
    : site_(site), options_(options) {}

void LaneConstraint::Reset() {
  aisle_ = -1;
  segment_ = -1;
  stable_count_ = 0;
}

LaneStep LaneConstraint::Apply(double t, Tracker* tracker) {
  LaneStep step;
  auto release = [&]() {
    Reset();
    step.state = LaneState::kReleased;
    return step;
  };
  if (site_ == nullptr || tracker == nullptr || !tracker->valid()) return release();

  const Vec2 p = tracker->state().head<2>();
  const Vec2 v = tracker->state().tail<2>();
  const double speed = v.norm();
  // Without motion the heading is noise: an AGV standing in an aisle is not evidence of its lane.
  if (!(speed >= options_.min_speed)) return release();

  LaneQuery query;
  query.heading = std::atan2(v.y(), v.x());
  query.max_heading_error = options_.max_heading_error;
  query.max_outside = 0.0;
  const LaneMatch match = NearestLane(*site_, p, query);
  if (match.aisle == nullptr || !match.within_width) return release();
  step.aisle = match.index;
  step.segment = match.segment;
  step.lateral = match.lateral;
  // Heading re-checked here: the contract of NearestLane leaves it to the query, this keeps our
  // own.
  if (match.heading_error > options_.max_heading_error) return release();
  // Near a turn or an end the vehicle leaves the line: release before it does.
  if (match.to_turn < options_.end_margin) return release();

  if (match.index != aisle_ || match.segment != segment_) {
    aisle_ = match.index;
    segment_ = match.segment;
    stable_count_ = 0;
  }
  ++stable_count_;
  if (stable_count_ < options_.stable_updates) {
    step.state = LaneState::kCandidate;
    return step;
  }

  const double sigma = options_.lateral_sigma > 0.0 ? options_.lateral_sigma
                                                    : options_.width_fraction * match.aisle->width;
  if (!(sigma > 0.0)) {
    step.state = LaneState::kCandidate;
    return step;
  }
  const Vec2 n(-match.direction.y(), match.direction.x());
  // n . p = n . c: the line through the projected point along the lane.
  const TrackUpdate u =
      tracker->UpdateLinear(t, n, Vec2::Zero(), n.dot(match.projected), sigma, options_.gate);
  if (u == TrackUpdate::kGated) {
    step.state = LaneState::kGated;
    return step;
  }
  if (u != TrackUpdate::kAccepted) return release();
  if (options_.lateral_velocity_sigma > 0.0) {
    tracker->UpdateLinear(t, Vec2::Zero(), n, 0.0, options_.lateral_velocity_sigma, options_.gate);
  }
  step.state = LaneState::kConstrained;
  return step;
}

}  // namespace rtls::core
