#include "core/engine.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "core/ranging.h"

namespace rtls::core {
namespace {

// A 20 x 10 m hall: six anchors at 4 m, two zones side by side, one aisle along y = 5.
Site Hall() {
  Site s;
  s.name = "hall";
  s.bounds_min = Vec2(0, 0);
  s.bounds_max = Vec2(20, 10);
  s.tag_height = 1.0;
  const double xy[6][2] = {{0, 0}, {10, 0}, {20, 0}, {0, 10}, {10, 10}, {20, 10}};
  for (int i = 0; i < 6; ++i) {
    s.anchors.push_back({"A" + std::to_string(i), Vec3(xy[i][0], xy[i][1], 4.0), 0.0});
  }
  s.zones.push_back({"W", "West", {Vec2(0, 0), Vec2(10, 0), Vec2(10, 10), Vec2(0, 10)}, {}});
  s.zones.push_back({"E", "East", {Vec2(10, 0), Vec2(20, 0), Vec2(20, 10), Vec2(10, 10)}, {}});
  s.aisles.push_back({"L1", {Vec2(1, 5), Vec2(19, 5)}, 2.0});
  s.tags.push_back({"agv", TagKind::kAgv, 1.0, std::nullopt});
  s.tags.push_back({"box", TagKind::kItem, 1.0, std::nullopt});
  s.tags.push_back({"ref", TagKind::kReference, 1.0, Vec3(5, 3, 1.0)});
  s.radio.range_sigma = 0.05;
  return s;
}

RangeEpoch Epoch(const Site& site, const std::string& tag, double t, const Vec3& p,
                 std::mt19937_64* rng, double sigma = 0.05) {
  std::normal_distribution<double> n(0.0, sigma);
  RangeEpoch e;
  e.tag = tag;
  e.t = t;
  for (const Anchor& a : site.anchors)
    e.ranges.push_back({a.id, (p - a.pos).norm() + n(*rng), {}, {}});
  return e;
}

TEST(Engine, UnknownAnchorIsRefusedNamingTheFieldAndChangesNothing) {
  Engine engine(Hall());
  std::mt19937_64 rng(1);
  RangeEpoch e = Epoch(engine.site(), "agv", 100.0, Vec3(5, 5, 1), &rng);
  e.ranges[2].anchor = "NOPE";
  EngineOutput out;
  const Status st = engine.Push(e, 100.0, &out);
  ASSERT_FALSE(st.ok());
  EXPECT_NE(st.message().find("ranges[2].anchor"), std::string::npos) << st.message();
  EXPECT_TRUE(out.fixes.empty());
  EXPECT_EQ(engine.Latest("agv"), nullptr);
}

TEST(Engine, NonFiniteDistanceIsRefused) {
  Engine engine(Hall());
  std::mt19937_64 rng(1);
  RangeEpoch e = Epoch(engine.site(), "agv", 100.0, Vec3(5, 5, 1), &rng);
  e.ranges[0].d = std::nan("");
  EngineOutput out;
  const Status st = engine.Push(e, 100.0, &out);
  EXPECT_NE(st.message().find("ranges[0].d"), std::string::npos) << st.message();
}

TEST(Engine, RangeEpochGivesAFixNearTheTruth) {
  Engine engine(Hall());
  std::mt19937_64 rng(2);
  EngineOutput out;
  const Vec3 truth(7.0, 4.0, 1.0);
  ASSERT_TRUE(engine.Push(Epoch(engine.site(), "box", 10.0, truth, &rng), 10.0, &out).ok());
  ASSERT_EQ(out.fixes.size(), 1u);
  const Fix& f = out.fixes[0];
  EXPECT_EQ(f.tag, "box");
  EXPECT_EQ(f.source, FixSource::kRanges);
  EXPECT_FALSE(f.filtered);  // items are not tracked
  EXPECT_EQ(f.anchors, 6);
  // Six anchors, sigma 5 cm: the error is a few cm; 0.25 m is > 10 sigma of the fix.
  EXPECT_LT((f.pos - truth).head<2>().norm(), 0.25);
  EXPECT_DOUBLE_EQ(f.pos.z(), 1.0);  // solved in 2D at the listed height
  EXPECT_EQ(f.zone, "W");
  EXPECT_GT(f.cov(0, 0), 0.0);
}

TEST(Engine, UnlistedTagIsCreatedUnlessStrict) {
  std::mt19937_64 rng(3);
  {
    Engine engine(Hall());
    EngineOutput out;
    ASSERT_TRUE(
        engine.Push(Epoch(engine.site(), "stranger", 1.0, Vec3(3, 3, 1), &rng), 1.0, &out).ok());
    EXPECT_EQ(engine.KindOf("stranger"), TagKind::kUnknown);
    EXPECT_NE(engine.Latest("stranger"), nullptr);
  }
  EngineOptions strict;
  strict.strict_tags = true;
  Engine engine(Hall(), strict);
  EngineOutput out;
  const Status st =
      engine.Push(Epoch(engine.site(), "stranger", 1.0, Vec3(3, 3, 1), &rng), 1.0, &out);
  EXPECT_FALSE(st.ok());
  EXPECT_NE(st.message().find("tag"), std::string::npos);
}

TEST(Engine, TwrExchangesOfOneTimeFormOneEpoch) {
  const Site site = Hall();
  Engine engine(site);
  const Vec3 truth(12.0, 6.0, 1.0);
  EngineOutput out;
  // Exact double-sided exchanges (no drift): every formula gives the distance.
  for (const Anchor& a : site.anchors) {
    TwrExchange x;
    x.tag = "agv";
    x.anchor = a.id;
    x.t = 50.0;
    const double tof = (truth - a.pos).norm() / kSpeedOfLight;
    x.ra = 2 * tof + 300e-6;
    x.db = 300e-6;
    x.rb = 2 * tof + 400e-6;
    x.da = 400e-6;
    ASSERT_TRUE(engine.Push(x, 50.0, &out).ok());
  }
  EXPECT_TRUE(out.fixes.empty());  // the epoch is still open
  engine.Tick(50.01, &out);        // before the 50 ms window
  EXPECT_TRUE(out.fixes.empty());
  engine.Tick(50.06, &out);  // after it
  ASSERT_EQ(out.fixes.size(), 1u);
  EXPECT_EQ(out.fixes[0].source, FixSource::kTwr);
  EXPECT_EQ(out.fixes[0].anchors, 6);
  EXPECT_LT((out.fixes[0].pos - truth).head<2>().norm(), 1e-3);
}

TEST(Engine, TwrEpochClosesWhenALaterTimeArrives) {
  const Site site = Hall();
  Engine engine(site);
  const Vec3 truth(4.0, 6.0, 1.0);
  EngineOutput out;
  for (double t : {1.0, 1.1}) {
    for (const Anchor& a : site.anchors) {
      TwrExchange x;
      x.tag = "box";
      x.anchor = a.id;
      x.t = t;
      const double tof = (truth - a.pos).norm() / kSpeedOfLight;
      x.ra = 2 * tof + 300e-6;
      x.db = 300e-6;
      ASSERT_TRUE(engine.Push(x, t, &out).ok());
    }
  }
  ASSERT_EQ(out.fixes.size(), 1u);  // the t = 1.0 epoch, closed by the first t = 1.1 exchange
  EXPECT_DOUBLE_EQ(out.fixes[0].t, 1.0);
  engine.Flush(&out);
  EXPECT_EQ(out.fixes.size(), 2u);
}

TEST(Engine, AgvFixesAreFilteredAndBeatTheRawFixes) {
  Site site = Hall();
  site.radio.range_sigma = 0.1;  // the noise below
  EngineOptions raw_options;
  raw_options.tracking = false;
  Engine tracked(site), raw(site, raw_options);
  std::mt19937_64 rng(4);
  double ss_tracked = 0.0, ss_raw = 0.0;
  int n = 0;
  // Driving along the aisle at 1 m/s, 10 Hz, for 15 s.
  for (int k = 0; k < 150; ++k) {
    const double t = 1000.0 + 0.1 * k;
    const Vec3 truth(2.0 + 0.1 * k, 5.0, 1.0);
    const RangeEpoch e = Epoch(site, "agv", t, truth, &rng, 0.1);
    EngineOutput a, b;
    ASSERT_TRUE(tracked.Push(e, t, &a).ok());
    ASSERT_TRUE(raw.Push(e, t, &b).ok());
    ASSERT_EQ(a.fixes.size(), 1u);
    ASSERT_EQ(b.fixes.size(), 1u);
    if (k >= 20) {  // after the filter settles
      EXPECT_TRUE(a.fixes[0].filtered);
      ss_tracked += (a.fixes[0].pos - truth).head<2>().squaredNorm();
      ss_raw += (b.fixes[0].pos - truth).head<2>().squaredNorm();
      ++n;
    }
  }
  EXPECT_LT(std::sqrt(ss_tracked / n), 0.7 * std::sqrt(ss_raw / n));
}

TEST(Engine, TooFewAnchorsStillUpdateARunningTrack) {
  const Site site = Hall();
  Engine engine(site);
  std::mt19937_64 rng(5);
  EngineOutput out;
  for (int k = 0; k < 20; ++k) {
    const double t = 0.1 * k;
    ASSERT_TRUE(engine.Push(Epoch(site, "agv", t, Vec3(5, 5, 1), &rng), t, &out).ok());
  }
  out.fixes.clear();
  RangeEpoch two = Epoch(site, "agv", 2.0, Vec3(5, 5, 1), &rng);
  two.ranges.resize(2);  // a gateway reporting two anchors: no fix of its own
  ASSERT_TRUE(engine.Push(two, 2.0, &out).ok());
  ASSERT_EQ(out.fixes.size(), 1u);
  EXPECT_TRUE(out.fixes[0].filtered);
  EXPECT_EQ(out.fixes[0].anchors, 2);

  // Two ranges 20 m off: both gated, so nothing was measured and no fix is published.
  out.fixes.clear();
  RangeEpoch wild = Epoch(site, "agv", 2.1, Vec3(5, 5, 1), &rng);
  wild.ranges.resize(2);
  for (Range& r : wild.ranges) r.d += 20.0;
  ASSERT_TRUE(engine.Push(wild, 2.1, &out).ok());
  EXPECT_TRUE(out.fixes.empty());
}

TEST(Engine, ZoneEventsHaveHysteresis) {
  const Site site = Hall();
  EngineOptions options;
  options.tracking = false;
  options.zone_margin = 0.5;
  Engine engine(site, options);
  std::mt19937_64 rng(6);
  std::vector<ZoneEvent> events;
  // From x = 8 to 12 and back to 9.8: crossing x = 10 by less than the margin on the way back
  // must not leave East.
  const double xs[] = {8.0, 8.5, 9.0, 9.7, 10.2, 10.8, 11.5, 12.0, 10.2, 9.8, 9.7};
  for (size_t k = 0; k < std::size(xs); ++k) {
    EngineOutput out;
    const double t = static_cast<double>(k);
    ASSERT_TRUE(engine.Push(Epoch(site, "box", t, Vec3(xs[k], 5, 1), &rng, 0.005), t, &out).ok());
    for (const ZoneEvent& e : out.events) events.push_back(e);
  }
  // enter W at 8.0 (2 m inside); exit W and enter E once x > 10.5 (at 10.8); 9.8 and 9.7 are
  // within 0.5 m of East's edge, so East holds.
  ASSERT_EQ(events.size(), 3u);
  EXPECT_TRUE(events[0].enter);
  EXPECT_EQ(events[0].zone, "W");
  EXPECT_FALSE(events[1].enter);
  EXPECT_EQ(events[1].zone, "W");
  EXPECT_TRUE(events[2].enter);
  EXPECT_EQ(events[2].zone, "E");
  EXPECT_DOUBLE_EQ(events[2].t, 5.0);
}

TEST(Engine, ReferenceTagsMeasureTheirZone) {
  const Site site = Hall();
  Engine engine(site);
  std::mt19937_64 rng(7);
  for (int k = 0; k < 200; ++k) {
    EngineOutput out;
    const double t = 0.1 * k;
    ASSERT_TRUE(engine.Push(Epoch(site, "ref", t, Vec3(5, 3, 1), &rng), t, &out).ok());
  }
  const ZoneStats w = engine.Stats("W", 20.0);
  EXPECT_EQ(w.measured.n, 200);
  // Six anchors at sigma 5 cm: the bound is a few cm; the measured RMSE is of that order.
  EXPECT_GT(w.predicted_rmse, 0.0);
  EXPECT_LT(w.measured.rmse, 3.0 * w.predicted_rmse + 0.02);
  EXPECT_GT(w.fixes_per_s, 0.0);
  const ZoneStats e = engine.Stats("E", 20.0);
  EXPECT_EQ(e.measured.n, 0);
  EXPECT_EQ(e.fixes_per_s, 0.0);
}

TEST(Engine, PredictionCountsOnlyTheAnchorsATagCanUse) {
  // A rack 5 m high along y = 5 (x 2..18) hides the far wall's anchors from most of each half.
  Site racked = Hall();
  racked.shelves.push_back({"R1", {Vec2(2, 4.8), Vec2(18, 4.8), Vec2(18, 5.2), Vec2(2, 5.2)}, 5.0});
  EngineOptions every;
  every.prediction.line_of_sight = false;
  every.prediction.max_links = 0;
  const double all = Engine(racked, every).Stats("W", 0.0).predicted_rmse;
  const double los = Engine(racked, EngineOptions{}).Stats("W", 0.0).predicted_rmse;
  EXPECT_GT(all, 0.0);
  // Fewer anchors, all on one side in most cells: a clearly worse bound.
  EXPECT_GT(los, 1.3 * all);
  // Without the rack the line-of-sight default sees every anchor (all 6 <= max_links).
  const Site open = Hall();
  EXPECT_NEAR(Engine(open, EngineOptions{}).Stats("W", 0.0).predicted_rmse,
              Engine(open, every).Stats("W", 0.0).predicted_rmse, 1e-12);
}

TEST(Engine, LiveStatisticsCountTheFixesOfTheLastWindowOnly) {
  const Site site = Hall();
  Engine engine(site);  // live_window 60 s
  std::mt19937_64 rng(3);
  // 200 fixes at 10 Hz, t = 0.0 .. 19.9, all in zone W.
  for (int k = 0; k < 200; ++k) {
    EngineOutput out;
    const double t = 0.1 * k;
    ASSERT_TRUE(engine.Push(Epoch(site, "ref", t, Vec3(5, 3, 1), &rng), t, &out).ok());
    ASSERT_EQ(out.fixes.size(), 1u);
  }
  // At t = 20 every fix is in the window: 200 / 60 s.
  EXPECT_NEAR(engine.Stats("W", 20.0).fixes_per_s, 200.0 / 60.0, 1e-9);
  // At t = 75 the window starts at 15: the 50 fixes of t = 15.0 .. 19.9.
  EXPECT_NEAR(engine.Stats("W", 75.0).fixes_per_s, 50.0 / 60.0, 1e-9);
  // At t = 100 none is left; before the first fix none has come yet.
  EXPECT_EQ(engine.Stats("W", 100.0).fixes_per_s, 0.0);
  EXPECT_EQ(engine.Stats("W", -1.0).fixes_per_s, 0.0);
}

TEST(Engine, ItemDwellGivesAnEstimateBetterThanOneFix) {
  const Site site = Hall();
  Engine engine(site);
  std::mt19937_64 rng(8);
  const Vec3 truth(14.0, 7.5, 1.0);
  for (int k = 0; k < 300; ++k) {
    EngineOutput out;
    const double t = 0.5 * k;
    ASSERT_TRUE(engine.Push(Epoch(site, "box", t, truth, &rng), t, &out).ok());
  }
  const auto item = engine.Item("box");
  ASSERT_TRUE(item.has_value());
  // One fix: ~5 cm. The dwell's batch over ~300 epochs: well under 2 cm.
  EXPECT_LT((item->pos - truth).head<2>().norm(), 0.02);
  EXPECT_GT(item->sigma, 0.0);
  EXPECT_EQ(item->zone, "E");
  EXPECT_FALSE(engine.Item("agv").has_value());
}

TEST(Engine, TdoaArrivalsGiveAFix) {
  Site site = Hall();
  site.radio.mode = RadioMode::kTdoa;
  Engine engine(site);
  const Vec3 truth(6.0, 2.5, 1.0);
  TdoaBlink b;
  b.tag = "box";
  b.t = 3.0;
  for (const Anchor& a : site.anchors) {
    b.arrivals.push_back({a.id, 0.001 + (truth - a.pos).norm() / kSpeedOfLight});
  }
  EngineOutput out;
  ASSERT_TRUE(engine.Push(b, 3.0, &out).ok());
  ASSERT_EQ(out.fixes.size(), 1u);
  EXPECT_EQ(out.fixes[0].source, FixSource::kTdoa);
  EXPECT_LT((out.fixes[0].pos - truth).head<2>().norm(), 1e-3);
}

TEST(Engine, NlosRangeIsRejectedAndNamed) {
  const Site site = Hall();
  EngineOptions options;
  options.tracking = false;
  Engine engine(site, options);
  std::mt19937_64 rng(9);
  RangeEpoch e = Epoch(site, "box", 1.0, Vec3(6, 6, 1), &rng, 0.02);
  e.ranges[4].d += 1.5;  // A4 seen through a wall
  EngineOutput out;
  ASSERT_TRUE(engine.Push(e, 1.0, &out).ok());
  ASSERT_EQ(out.fixes.size(), 1u);
  ASSERT_EQ(out.fixes[0].rejected.size(), 1u);
  EXPECT_EQ(out.fixes[0].rejected[0], "A4");
  EXPECT_EQ(out.fixes[0].anchors, 5);
}

}  // namespace
}  // namespace rtls::core

namespace rtls::core {
namespace {

// --bus, a shard taken over: an engine that resumes a tag from its latest stored fix continues
// the track (the next fix is fused with it) and its zone membership (no second "enter").
TEST(Engine, AResumedTagContinuesItsTrackAndZoneWithoutASecondEnter) {
  std::mt19937_64 rng(7);
  Engine first(Hall());
  EngineOutput out;
  for (int i = 0; i <= 30; ++i) {
    const double t = 100.0 + 0.1 * i;
    ASSERT_TRUE(first.Push(Epoch(first.site(), "agv", t, Vec3(3 + 0.1 * i, 5, 1), &rng), t, &out));
  }
  ASSERT_NE(first.Latest("agv"), nullptr);
  const Fix last = *first.Latest("agv");
  EXPECT_EQ(last.zone, "W");
  const RangeEpoch next = Epoch(first.site(), "agv", 103.1, Vec3(6.1, 5, 1), &rng);

  Engine resumed(Hall());
  resumed.Resume(last);
  ASSERT_NE(resumed.Latest("agv"), nullptr);
  EXPECT_EQ(resumed.Latest("agv")->t, last.t);
  EngineOutput a;
  ASSERT_TRUE(resumed.Push(next, 103.1, &a));
  ASSERT_EQ(a.fixes.size(), 1u);
  EXPECT_TRUE(a.events.empty()) << "resumed inside W: no second enter";

  Engine fresh(Hall());
  EngineOutput b;
  ASSERT_TRUE(fresh.Push(next, 103.1, &b));
  ASSERT_EQ(b.fixes.size(), 1u);
  ASSERT_EQ(b.events.size(), 1u);  // a fresh engine sees the tag enter W
  // The resumed track fuses the epoch with the fix it resumed from: a smaller covariance than a
  // track that starts at this epoch.
  EXPECT_LT(a.fixes[0].cov(0, 0), b.fixes[0].cov(0, 0));
  EXPECT_NEAR(a.fixes[0].pos.x(), 6.1, 0.2);

  // A measurement older than the resumed fix (a redelivery) still gives its fix.
  EngineOutput late;
  ASSERT_TRUE(
      resumed.Push(Epoch(first.site(), "agv", 102.55, Vec3(5.55, 5, 1), &rng), 103.2, &late));
  ASSERT_EQ(late.fixes.size(), 1u);
  EXPECT_EQ(late.fixes[0].t, 102.55);
}

TEST(Engine, ResumeIgnoresANonFiniteFixAndAnUnlistedTagWhenStrict) {
  EngineOptions strict;
  strict.strict_tags = true;
  Engine engine(Hall(), strict);
  Fix f;
  f.tag = "stranger";
  f.t = 100.0;
  f.pos = Vec3(5, 5, 1);
  engine.Resume(f);
  EXPECT_EQ(engine.Latest("stranger"), nullptr);
  f.tag = "agv";
  f.pos.x() = std::nan("");
  engine.Resume(f);
  EXPECT_EQ(engine.Latest("agv"), nullptr);
}

}  // namespace
}  // namespace rtls::core
