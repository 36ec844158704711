// The created fences' entry and exit with the omlox tolerances and delays (server/omlox_fences.h,
// OMLOX.md section 6), on a 10 m x 10 m square fence.
#include "server/omlox_fences.h"

#include <gtest/gtest.h>

#include <string>
#include <vector>

namespace rtls::server::omlox {
namespace {

Fence Square() {
  Fence f;
  f.id = "f1";
  f.foreign_id = "dock";
  f.polygon = Polygon{{{0, 0}, {10, 0}, {10, 10}, {0, 10}}};
  return f;
}

// One position of p1 at measurement time t = now; the events it and the expiry at `now` raise.
std::vector<FenceEvent> Step(FenceTracker& tracker, const Fence& f, const FenceRules& r, double x,
                             double now) {
  std::vector<FenceEvent> out;
  tracker.Update(f, r, "p1", {"t1"}, core::Vec2(x, 5), now, now, &out);
  tracker.Expire(now, &out);
  return out;
}

std::vector<FenceEvent> Expire(FenceTracker& tracker, double now) {
  std::vector<FenceEvent> out;
  tracker.Expire(now, &out);
  return out;
}

TEST(FenceTracker, DefaultsEnterOnTheFirstPositionInsideAndExitOnTheFirstOutside) {
  FenceTracker tracker;
  const Fence f = Square();
  const FenceRules r = ResolveRules(f, nullptr, nullptr);
  EXPECT_TRUE(Step(tracker, f, r, -1, 0.0).empty());
  const std::vector<FenceEvent> in = Step(tracker, f, r, 2, 1.0);
  ASSERT_EQ(in.size(), 1u);
  EXPECT_EQ(in[0].event_type, "region_entry");
  EXPECT_EQ(in[0].fence_id, "f1");
  EXPECT_EQ(in[0].provider_id, "p1");
  EXPECT_EQ(in[0].trackables, std::vector<std::string>{"t1"});
  EXPECT_TRUE(Step(tracker, f, r, 5, 2.0).empty());
  const std::vector<FenceEvent> out = Step(tracker, f, r, 10.1, 3.0);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].event_type, "region_exit");
  EXPECT_EQ(out[0].exit_time, 3.0);
  EXPECT_EQ(out[0].entry_time, 1.0);
}

TEST(FenceTracker, ExitToleranceHoldsWithinTheBandUntilTheToleranceTimeout) {
  FenceTracker tracker;
  Fence f = Square();
  f.exit_tolerance = 1.0;
  f.tolerance_timeout = 2000;
  const FenceRules r = ResolveRules(f, nullptr, nullptr);
  ASSERT_EQ(Step(tracker, f, r, 5, 0.0).size(), 1u);
  // 0.5 m outside: within the 1 m band; the exit is due 2 s after the first such position.
  EXPECT_TRUE(Step(tracker, f, r, 10.5, 1.0).empty());
  EXPECT_TRUE(Step(tracker, f, r, 10.5, 2.5).empty());
  EXPECT_TRUE(Expire(tracker, 2.9).empty());
  const std::vector<FenceEvent> out = Expire(tracker, 3.0);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].event_type, "region_exit");
  // Measurement time of the last position (2.5) + the 0.5 s from it to the deadline (3.0).
  EXPECT_DOUBLE_EQ(*out[0].exit_time, 3.0);
}

TEST(FenceTracker, ComingBackCancelsAPendingExitDelay) {
  FenceTracker tracker;
  Fence f = Square();
  f.exit_delay = 1000;
  const FenceRules r = ResolveRules(f, nullptr, nullptr);
  ASSERT_EQ(Step(tracker, f, r, 5, 0.0).size(), 1u);
  EXPECT_TRUE(Step(tracker, f, r, 12, 1.0).empty());  // beyond: exit due at 2.0
  EXPECT_TRUE(Step(tracker, f, r, 9, 1.5).empty());   // back in: cancelled
  EXPECT_TRUE(Expire(tracker, 5.0).empty());
  EXPECT_EQ(tracker.inside(), 1u);
  EXPECT_TRUE(Step(tracker, f, r, 12, 6.0).empty());
  ASSERT_EQ(Expire(tracker, 7.0).size(), 1u);
  EXPECT_EQ(tracker.inside(), 0u);
}

TEST(FenceTracker, TimeoutExitsWithoutAnyNewPosition) {
  FenceTracker tracker;
  Fence f = Square();
  f.timeout = 3000;
  const FenceRules r = ResolveRules(f, nullptr, nullptr);
  ASSERT_EQ(Step(tracker, f, r, 5, 10.0).size(), 1u);
  EXPECT_TRUE(Expire(tracker, 12.9).empty());
  const std::vector<FenceEvent> out = Expire(tracker, 13.0);
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(out[0].event_type, "region_exit");
}

TEST(FenceTracker, ProviderOverridesTrackableOverridesFence) {
  Fence f = Square();
  f.exit_delay = 100;
  f.timeout = 1000;
  Trackable t;
  t.exit_delay = 200;
  t.fence_timeout = 2000;
  Provider p;
  p.exit_delay = 300;
  const FenceRules r = ResolveRules(f, &t, &p);
  EXPECT_EQ(r.exit_delay, 300);
  EXPECT_EQ(r.timeout, 2000);
  EXPECT_EQ(ResolveRules(f, &t, nullptr).exit_delay, 200);
  EXPECT_EQ(ResolveRules(f, nullptr, nullptr).exit_delay, 100);
}

TEST(FenceTracker, ACircleFenceIsItsPointAndRadius) {
  Fence f;
  f.id = "c";
  f.point = core::Vec2(0, 0);
  f.radius = 2.0;
  EXPECT_NEAR(OutsideDistance(f, core::Vec2(3, 0)), 1.0, 1e-12);
  EXPECT_NEAR(OutsideDistance(f, core::Vec2(1, 0)), -1.0, 1e-12);
  EXPECT_NEAR(OutsideDistance(Square(), core::Vec2(11, 5)), 1.0, 1e-12);
  EXPECT_NEAR(OutsideDistance(Square(), core::Vec2(9, 5)), -1.0, 1e-12);
}

TEST(FenceTracker, ADeletedFenceIsForgotten) {
  FenceTracker tracker;
  const Fence f = Square();
  ASSERT_EQ(Step(tracker, f, ResolveRules(f, nullptr, nullptr), 5, 0.0).size(), 1u);
  tracker.Keep({"other"});
  EXPECT_EQ(tracker.inside(), 0u);
}

}  // namespace
}  // namespace rtls::server::omlox
