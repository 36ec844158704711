#include "core/proximity.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

namespace rtls::core {
namespace {

ProximityOptions Options() {
  ProximityOptions o;
  o.distance = 2.0;
  o.hysteresis = 0.5;
  o.contact_distance = 1.0;
  o.timeout = 1.0;
  return o;
}

int Count(const std::vector<ProximityEvent>& events, ProximityPhase phase) {
  int n = 0;
  for (const ProximityEvent& e : events) n += e.phase == phase ? 1 : 0;
  return n;
}

TEST(TimeToContact, HeadOnApproachReachesTheContactDistance) {
  // 10 m apart closing at 2 m/s: the distance is 1 m after (10 - 1) / 2 = 4.5 s.
  const std::optional<double> s = TimeToContact(Vec2(10, 0), Vec2(-2, 0), 1.0);
  ASSERT_TRUE(s.has_value());
  EXPECT_NEAR(*s, 4.5, 1e-12);
}

TEST(TimeToContact, OffsetApproachSolvesTheQuadratic) {
  // r = (10, 0.6), v = (-2, 0), c = 1: |r + v s| = 1 <=> (10 - 2 s)^2 + 0.36 = 1 <=> 10 - 2 s =
  // 0.8 => s = 4.6.
  const std::optional<double> s = TimeToContact(Vec2(10, 0.6), Vec2(-2, 0), 1.0);
  ASSERT_TRUE(s.has_value());
  EXPECT_NEAR(*s, 4.6, 1e-12);
}

TEST(TimeToContact, NoneWhenPassingWideRecedingOrStill) {
  EXPECT_FALSE(TimeToContact(Vec2(10, 3), Vec2(-2, 0), 1.0).has_value());  // misses by 3 m
  EXPECT_FALSE(TimeToContact(Vec2(10, 0), Vec2(2, 0), 1.0).has_value());   // moving apart
  EXPECT_FALSE(TimeToContact(Vec2(10, 0), Vec2(0, 0), 1.0).has_value());   // still
  EXPECT_EQ(TimeToContact(Vec2(0.5, 0), Vec2(1, 0), 1.0), 0.0);            // within c already
}

TEST(ProximityMonitor, PersonWalkingPastAnAgvStartsOnceAndEndsOnce) {
  ProximityMonitor m(Options());
  std::vector<ProximityEvent> events;
  // The AGV stands at the origin; the person walks along y = 0.5 from x = 10 to x = -10 at
  // 1 m/s, one fix every 0.1 s (the AGV reports at the same times).
  double start_x = 0, end_x = 0;
  for (int k = 0; k <= 200; ++k) {
    const double t = 0.1 * k;
    const double x = 10.0 - t;
    // The AGV's fix sees the person's track extrapolated to t (x, exactly: constant velocity).
    const std::size_t before = events.size();
    m.Update("agv-1", TagKind::kAgv, t, Vec2(0, 0), Vec2(0, 0), &events);
    m.Update("person-1", TagKind::kPerson, t, Vec2(x, 0.5), Vec2(-1, 0), &events);
    for (std::size_t i = before; i < events.size(); ++i) {
      if (events[i].phase == ProximityPhase::kStart) start_x = x;
      if (events[i].phase == ProximityPhase::kEnd) end_x = x;
    }
  }
  EXPECT_EQ(Count(events, ProximityPhase::kStart), 1);
  EXPECT_EQ(Count(events, ProximityPhase::kEnd), 1);
  EXPECT_GT(Count(events, ProximityPhase::kOngoing), 0);
  // Start at the first x with hypot(x, 0.5) < 2 (x < 1.936: x = 1.9); end at the first with
  // hypot(x, 0.5) > 2.5 (x < -2.449: x = -2.5).
  EXPECT_NEAR(start_x, 1.9, 1e-9);
  EXPECT_NEAR(end_x, -2.5, 1e-9);
  // While approaching, the time to contact counts down: at x = 1.9 it is (1.9 - sqrt(1 - 0.25))
  // / 1 = 1.034 s.
  for (const ProximityEvent& e : events) {
    if (e.phase != ProximityPhase::kStart) continue;
    EXPECT_EQ(e.agv, "agv-1");
    EXPECT_EQ(e.person, "person-1");
    ASSERT_TRUE(e.time_to_contact.has_value());
    EXPECT_NEAR(*e.time_to_contact, 1.9 - std::sqrt(0.75), 1e-9);
  }
}

TEST(ProximityMonitor, HysteresisKeepsAPairAlongTheEdgeAsOneEvent) {
  ProximityMonitor m(Options());
  std::vector<ProximityEvent> events;
  // The person walks back and forth between 1.9 and 2.4 m: below 2 (start) but never beyond 2.5.
  for (int k = 0; k < 100; ++k) {
    const double t = 0.1 * k;
    const double d = k % 2 == 0 ? 1.9 : 2.4;
    m.Update("agv-1", TagKind::kAgv, t, Vec2(0, 0), Vec2(0, 0), &events);
    m.Update("person-1", TagKind::kPerson, t, Vec2(d, 0), Vec2(0, 0), &events);
  }
  EXPECT_EQ(Count(events, ProximityPhase::kStart), 1);
  EXPECT_EQ(Count(events, ProximityPhase::kEnd), 0);
  EXPECT_EQ(m.active_pairs(), 1u);
}

TEST(ProximityMonitor, APairIsReleasedWhenOneTagFallsSilent) {
  ProximityMonitor m(Options());
  std::vector<ProximityEvent> events;
  m.Update("agv-1", TagKind::kAgv, 0.0, Vec2(0, 0), Vec2(0, 0), &events);
  m.Update("person-1", TagKind::kPerson, 0.0, Vec2(1, 0), Vec2(0, 0), &events);
  ASSERT_EQ(Count(events, ProximityPhase::kStart), 1);
  // Only the AGV reports from here on; past the 1 s timeout the pair ends, at the last time both
  // were seen.
  for (int k = 1; k <= 15; ++k) m.Update("agv-1", TagKind::kAgv, 0.1 * k, Vec2(0, 0), {}, &events);
  ASSERT_EQ(Count(events, ProximityPhase::kEnd), 1);
  EXPECT_EQ(events.back().phase, ProximityPhase::kEnd);
  EXPECT_DOUBLE_EQ(events.back().t, 0.0);
  EXPECT_EQ(m.active_pairs(), 0u);
}

TEST(ProximityMonitor, OnlyAgvsAgainstPeopleAndNothingWhenOff) {
  ProximityMonitor m(Options());
  std::vector<ProximityEvent> events;
  m.Update("agv-1", TagKind::kAgv, 0.0, Vec2(0, 0), {}, &events);
  m.Update("agv-2", TagKind::kAgv, 0.0, Vec2(0.5, 0), {}, &events);
  m.Update("item-1", TagKind::kItem, 0.0, Vec2(0.2, 0), {}, &events);
  m.Update("person-1", TagKind::kPerson, 0.0, Vec2(30, 0), {}, &events);
  m.Update("person-2", TagKind::kPerson, 0.0, Vec2(30.5, 0), {}, &events);
  EXPECT_TRUE(events.empty());
  ProximityMonitor off{ProximityOptions{}};
  off.Update("agv-1", TagKind::kAgv, 0.0, Vec2(0, 0), {}, &events);
  off.Update("person-1", TagKind::kPerson, 0.0, Vec2(0.1, 0), {}, &events);
  EXPECT_TRUE(events.empty());
}

TEST(ProximityMonitor, ComparesAtOneTimeByExtrapolatingTheOtherTrack) {
  ProximityMonitor m(Options());
  std::vector<ProximityEvent> events;
  // The AGV's last fix: x = 5 at t = 0, driving towards the person at 2 m/s. The person's fix at
  // t = 0.5 (x = 2.5): the AGV is then at 5 - 1 = 4 m, 1.5 m away: close.
  m.Update("agv-1", TagKind::kAgv, 0.0, Vec2(5, 0), Vec2(-2, 0), &events);
  m.Update("person-1", TagKind::kPerson, 0.5, Vec2(2.5, 0), Vec2(0, 0), &events);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_NEAR(events[0].distance, 1.5, 1e-12);
  EXPECT_NEAR(events[0].agv_pos.x(), 4.0, 1e-12);
}

TEST(ProximityOptions, ValidNamesTheField) {
  ProximityOptions o = Options();
  std::string why;
  EXPECT_TRUE(o.Valid(&why));
  o.timeout = 0;
  EXPECT_FALSE(o.Valid(&why));
  EXPECT_EQ(why.rfind("proximity.timeout", 0), 0u) << why;
}

}  // namespace
}  // namespace rtls::core
