#include "core/lane_constraint.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <random>

namespace rtls::core {
namespace {

// One straight aisle along the x axis, centre line y = 0 from x = 0 to x = 40, 2.8 m wide (the
// contract's example width): it spans y in [-1.4, 1.4].
Site OneAisleSite() {
  Site site;
  site.name = "lane-test";
  site.bounds_min = Vec2(-10, -10);
  site.bounds_max = Vec2(50, 10);
  Aisle aisle;
  aisle.id = "A01";
  aisle.polyline = {Vec2(0, 0), Vec2(40, 0)};
  aisle.width = 2.8;
  site.aisles.push_back(aisle);
  return site;
}

struct DriveResult {
  double lateral_rmse = 0.0;  // m, |estimated y - true y| RMS over the scored steps
  double mean_lateral_error = 0.0;
  double along_rmse = 0.0;
  int constrained = 0;           // steps where the constraint was applied
  int constrained_near_end = 0;  // ... of them within end_margin of the aisle's ends
  int candidate_steps = 0;
  std::vector<LaneState> states;
};

// Drives `truth` (position at t) for `duration` s with 10 Hz fixes of `fix_sigma`, optionally with
// the lane constraint. Scores the steps after 2 s (the track has settled). Seeded, so runs with and
// without the constraint see the same fixes.
DriveResult Drive(const std::function<Vec2(double)>& truth, double duration, bool lane,
                  const LaneOptions& lane_options, double fix_sigma = 0.15) {
  const Site site = OneAisleSite();
  TrackerOptions options;
  options.accel_sigma = 0.3;
  Tracker tracker(options);
  LaneConstraint constraint(&site, lane_options);
  std::mt19937_64 rng(42);
  std::normal_distribution<double> gauss(0.0, fix_sigma);
  Mat3 cov = Mat3::Zero();
  cov(0, 0) = cov(1, 1) = fix_sigma * fix_sigma;
  cov(2, 2) = 1e-4;
  DriveResult r;
  double lat2 = 0.0, lat = 0.0, along2 = 0.0;
  int n = 0;
  for (int k = 0; 0.1 * k <= duration; ++k) {
    const double t = 0.1 * k;
    const Vec2 p = truth(t);
    const Vec3 z(p.x() + gauss(rng), p.y() + gauss(rng), 1.0);
    const TrackUpdate u = tracker.UpdateFix(t, z, cov);
    LaneStep step;
    if (lane && Applied(u)) step = constraint.Apply(t, &tracker);
    r.states.push_back(step.state);
    if (step.state == LaneState::kConstrained) {
      ++r.constrained;
      const double x = tracker.position().x();
      if (x < lane_options.end_margin || x > 40.0 - lane_options.end_margin) {
        ++r.constrained_near_end;
      }
    }
    if (step.state == LaneState::kCandidate) ++r.candidate_steps;
    if (t >= 2.0) {
      const Vec2 e = tracker.position().head<2>() - p;
      lat2 += e.y() * e.y();
      lat += e.y();
      along2 += e.x() * e.x();
      ++n;
    }
  }
  r.lateral_rmse = std::sqrt(lat2 / n);
  r.mean_lateral_error = lat / n;
  r.along_rmse = std::sqrt(along2 / n);
  return r;
}

// A guided AGV: follows the centre line within a few cm, hence the tight sigmas.
LaneOptions GuidedAgv() {
  LaneOptions o;
  o.lateral_sigma = 0.05;
  o.lateral_velocity_sigma = 0.05;
  return o;
}

TEST(LaneConstraint, ReducesTheLateralErrorOnAStraightAisleDrive) {
  // 1 m/s along the centre line from x = 2 to x = 38.
  auto truth = [](double t) { return Vec2(2.0 + t, 0.0); };
  const DriveResult free = Drive(truth, 36.0, false, GuidedAgv());
  const DriveResult lane = Drive(truth, 36.0, true, GuidedAgv());
  std::printf(
      "straight aisle, 0.15 m fixes: lateral RMSE %.3f m free, %.3f m lane (%d steps "
      "constrained); along %.3f / %.3f m\n",
      free.lateral_rmse, lane.lateral_rmse, lane.constrained, free.along_rmse, lane.along_rmse);
  // With the lane sigma (5 cm) well below the filtered lateral sigma (~6 cm at 0.15 m fixes and
  // q = 0.09), the lateral error should at least halve; along the lane nothing changes much.
  EXPECT_LT(lane.lateral_rmse, 0.5 * free.lateral_rmse);
  EXPECT_GT(lane.constrained, 300);
  EXPECT_LT(lane.along_rmse, 1.2 * free.along_rmse);
}

TEST(LaneConstraint, WaitsForAStableAssociationBeforeApplying) {
  auto truth = [](double t) { return Vec2(5.0 + t, 0.0); };
  LaneOptions o = GuidedAgv();
  o.stable_updates = 4;
  const DriveResult lane = Drive(truth, 10.0, true, o);
  // The first steps are released (speed still near 0 while the velocity settles), then
  // stable_updates - 1 = 3 candidates before the first constrained step.
  int first_constrained = -1;
  for (size_t i = 0; i < lane.states.size(); ++i) {
    if (lane.states[i] == LaneState::kConstrained) {
      first_constrained = static_cast<int>(i);
      break;
    }
  }
  ASSERT_GE(first_constrained, 3);
  for (int i = first_constrained - 3; i < first_constrained; ++i) {
    EXPECT_EQ(lane.states[static_cast<size_t>(i)], LaneState::kCandidate) << i;
  }
}

TEST(LaneConstraint, DoesNotPullATagDrivingParallelJustOutsideTheAisle) {
  // 15 cm beyond the aisle's edge (y = 1.4 + 0.15), fixes of 5 cm: the filtered track stays outside
  // the width (4 cm sigma makes the 15 cm a 3.75-sigma excursion, and it must last 3 updates).
  auto truth = [](double t) { return Vec2(2.0 + t, 1.55); };
  const DriveResult free = Drive(truth, 36.0, false, GuidedAgv(), 0.05);
  const DriveResult lane = Drive(truth, 36.0, true, GuidedAgv(), 0.05);
  EXPECT_EQ(lane.constrained, 0);
  EXPECT_DOUBLE_EQ(lane.lateral_rmse, free.lateral_rmse);
  EXPECT_NEAR(lane.mean_lateral_error, 0.0, 0.02);
}

TEST(LaneConstraint, DoesNotPullATagCrossingTheAislePerpendicularly) {
  // Along x = 20 from y = -10 to y = +10 at 1 m/s: inside the aisle's width for 2.8 s, heading 90
  // degrees off its axis.
  auto truth = [](double t) { return Vec2(20.0, -10.0 + t); };
  const DriveResult free = Drive(truth, 20.0, false, GuidedAgv());
  const DriveResult lane = Drive(truth, 20.0, true, GuidedAgv());
  EXPECT_EQ(lane.constrained, 0);
  EXPECT_DOUBLE_EQ(lane.lateral_rmse, free.lateral_rmse);
  EXPECT_DOUBLE_EQ(lane.along_rmse, free.along_rmse);
}

TEST(LaneConstraint, IsReleasedNearTheEndsOfTheAisle) {
  // From x = -5 (outside) through the whole aisle to x = 45: constrained in the middle, never
  // within end_margin (1 m) of x = 0 or x = 40.
  auto truth = [](double t) { return Vec2(-5.0 + t, 0.0); };
  const DriveResult lane = Drive(truth, 50.0, true, GuidedAgv());
  EXPECT_GT(lane.constrained, 300);
  EXPECT_EQ(lane.constrained_near_end, 0);
}

TEST(LaneConstraint, DoesNotDragAVehicleDrivingOffCentreInsideTheAisle) {
  // 0.6 m left of the centre, well inside the 1.4 m half width, fixes of 5 cm: the
  // pseudo-measurement (lateral 0 with 5 cm sigma) has NIS ~ 0.6^2 / (0.04^2 + 0.05^2) ~ 88 > 6.63
  // and is gated.
  auto truth = [](double t) { return Vec2(2.0 + t, 0.6); };
  const DriveResult lane = Drive(truth, 36.0, true, GuidedAgv(), 0.05);
  EXPECT_EQ(lane.constrained, 0);
  EXPECT_NEAR(lane.mean_lateral_error, 0.0, 0.02);
}

TEST(LaneConstraint, IsReleasedAtATurnOfTheCentreLine) {
  // An L-shaped aisle (0, 0) -> (20, 0) -> (20, 20); the AGV follows it at 1 m/s with a 1 m radius
  // corner. Constrained on both legs, never within end_margin (1 m, along the line) of the corner.
  Site site;
  Aisle aisle;
  aisle.id = "L";
  aisle.polyline = {Vec2(0, 0), Vec2(20, 0), Vec2(20, 20)};
  aisle.width = 2.8;
  site.aisles.push_back(aisle);
  auto truth = [](double t) {
    const double s = 1.0 + t;  // arc length from (1, 0)
    const double r = 1.0, corner_start = 19.0, arc = 0.5 * M_PI * r;
    if (s <= corner_start) return Vec2(s, 0.0);
    if (s <= corner_start + arc) {
      const double a = (s - corner_start) / r;
      return Vec2(corner_start + r * std::sin(a), r * (1.0 - std::cos(a)));
    }
    return Vec2(20.0, 1.0 + (s - corner_start - arc));
  };
  Tracker tracker;
  LaneConstraint constraint(&site, GuidedAgv());
  std::mt19937_64 rng(17);
  std::normal_distribution<double> gauss(0.0, 0.1);
  Mat3 cov = Mat3::Identity() * 0.01;
  int first_leg = 0, second_leg = 0, near_corner = 0;
  for (int k = 0; k <= 370; ++k) {
    const double t = 0.1 * k;
    const Vec2 p = truth(t);
    if (!Applied(tracker.UpdateFix(t, Vec3(p.x() + gauss(rng), p.y() + gauss(rng), 1.0), cov))) {
      continue;
    }
    if (constraint.Apply(t, &tracker).state != LaneState::kConstrained) continue;
    const Vec2 e = tracker.position().head<2>();
    if ((e - Vec2(20, 0)).norm() < 1.0) ++near_corner;
    if (e.x() < 19.0) ++first_leg;
    if (e.y() > 1.0) ++second_leg;
  }
  EXPECT_GT(first_leg, 100);
  EXPECT_GT(second_leg, 100);
  EXPECT_EQ(near_corner, 0);
}

TEST(LaneConstraint, ReleasesAVehicleStandingStill) {
  const Site site = OneAisleSite();
  Tracker tracker;
  LaneConstraint constraint(&site, GuidedAgv());
  int constrained = 0;
  for (int k = 0; k < 100; ++k) {
    tracker.UpdateFix(0.1 * k, Vec3(20.0, 0.1, 1.0), Mat3::Identity() * 0.0025);
    if (constraint.Apply(0.1 * k, &tracker).state == LaneState::kConstrained) ++constrained;
  }
  // The velocity estimate stays near 0 < min_speed (0.2 m/s): no heading, no lane.
  EXPECT_EQ(constrained, 0);
}

TEST(LaneConstraint, DoesNothingToATrackThatIsNotInitialised) {
  const Site site = OneAisleSite();
  Tracker tracker;
  LaneConstraint constraint(&site);
  EXPECT_EQ(constraint.Apply(0.0, &tracker).state, LaneState::kReleased);
  EXPECT_FALSE(tracker.initialized());
}

}  // namespace
}  // namespace rtls::core
