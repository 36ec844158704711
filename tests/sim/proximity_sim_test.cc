// AGV-person proximity end to end in simulation (issue #16): the demo warehouse's AGVs drive its
// aisles and its people walk across them (sim/simulator.h, seeded); their simulated ranges go
// through the Engine (solver, tracker, lane constraint) with proximity on, and the events are
// compared with the ground truth: every approach that comes clearly under the distance is reported
// within 200 ms of measurement time, and no pair is reported close while it is clearly apart.
// "Clearly": by kMargin, beyond the fixes' error (about 0.1-0.3 m here). Prints its figures.
#include <gtest/gtest.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <utility>
#include <vector>

#include "core/engine.h"
#include "sim/simulator.h"
#include "test_util.h"

namespace rtls::sim {
namespace {

using core::TagKind;
using core::Vec2;

constexpr double kDistance = 3.0;    // m
constexpr double kHysteresis = 0.5;  // m
constexpr double kMargin = 0.5;      // m: what "clearly" under / apart means
constexpr double kLatency = 0.2;     // s of measurement time

core::Site DemoSite() {
  std::ifstream in(rtls::testing::SourceFile("config/demo-warehouse.json"));
  std::ostringstream s;
  s << in.rdbuf();
  core::Site site;
  const core::Status st = core::ParseSite(s.str(), &site);
  EXPECT_TRUE(st.ok()) << st.message();
  return site;
}

struct Truth {
  double t = 0.0;
  Vec2 pos = Vec2::Zero();
  Vec2 vel = Vec2::Zero();
  Vec2 At(double when) const { return pos + vel * (when - t); }
};

// One pair's ground truth and what was reported of it.
struct PairState {
  bool truth_close = false;  // truth under kDistance - kMargin since, and not yet beyond release
  double deep_since = 0.0;   // when the truth came under kDistance - kMargin
  std::optional<double> under_since;  // when the truth last came under kDistance itself
  bool satisfied = false;             // reported close for this approach
  bool reported = false;              // the engine's start..end
  double start_t = 0.0;               // of the reported start
};

TEST(ProximitySimulation, EveryClearApproachIsReportedQuicklyAndNoneWhileApart) {
  const core::Site site = DemoSite();
  std::vector<std::string> agvs, people;
  for (const core::TagInfo& t : site.tags) {
    if (t.kind == TagKind::kAgv) agvs.push_back(t.id);
    if (t.kind == TagKind::kPerson) people.push_back(t.id);
  }
  ASSERT_FALSE(agvs.empty());
  ASSERT_FALSE(people.empty());
  SimOptions o;
  o.seed = 7;
  o.start_time = 1765600000.0;
  o.rate_hz = 10.0;
  o.measure.type = ReportType::kRanges;
  o.tags = agvs;
  o.tags.insert(o.tags.end(), people.begin(), people.end());
  Simulator sim(site, o);
  core::EngineOptions eo;
  eo.proximity.distance = kDistance;
  eo.proximity.hysteresis = kHysteresis;
  core::Engine engine(site, eo);

  std::map<std::string, Truth> truth;
  std::map<std::pair<std::string, std::string>, PairState> pairs;
  int approaches = 0, starts = 0, ends = 0, missed = 0, false_close = 0;
  std::vector<double> latencies;
  double worst_latency = 0.0;
  std::vector<double> after_crossing;  // reported start - the truth's crossing of kDistance
  std::vector<SimReport> reports;
  const double duration = 900.0;
  for (double t = o.start_time; t < o.start_time + duration; t += 0.05) {
    reports.clear();
    sim.Step(t, &reports);
    for (const SimReport& r : reports) {
      truth[r.tag] = {r.t, r.true_pos.head<2>(), r.true_vel.head<2>()};
      core::EngineOutput out;
      (void)engine.Push(r.m, r.t, &out);
      engine.Tick(r.t, &out);
      // The reported side first: events at this report's time.
      for (const core::ProximityEvent& e : out.proximity) {
        PairState& p = pairs[{e.agv, e.person}];
        const double d = (truth[e.agv].At(e.t) - truth[e.person].At(e.t)).norm();
        if (e.phase == core::ProximityPhase::kStart) {
          ++starts;
          p.reported = true;
          p.start_t = e.t;
          if (d > kDistance + kMargin) ++false_close;
        } else if (e.phase == core::ProximityPhase::kOngoing) {
          if (d > kDistance + kHysteresis + kMargin) ++false_close;
        } else {
          ++ends;
          p.reported = false;
        }
      }
      // The truth side: the pairs of this tag, at this report's time.
      const bool is_agv = std::find(agvs.begin(), agvs.end(), r.tag) != agvs.end();
      for (const std::string& other : is_agv ? people : agvs) {
        auto it = truth.find(other);
        if (it == truth.end()) continue;
        const std::string& agv = is_agv ? r.tag : other;
        const std::string& person = is_agv ? other : r.tag;
        PairState& p = pairs[{agv, person}];
        const double d = (truth[agv].At(r.t) - truth[person].At(r.t)).norm();
        if (d < kDistance && !p.under_since && !p.truth_close) p.under_since = r.t;
        if (d > kDistance && !p.truth_close) p.under_since.reset();
        if (!p.truth_close && d < kDistance - kMargin) {
          p.truth_close = true;
          p.deep_since = r.t;
          p.satisfied = false;
          ++approaches;
        }
        if (p.truth_close && !p.satisfied && p.reported) {
          p.satisfied = true;
          const double latency = std::max(0.0, r.t - p.deep_since);
          latencies.push_back(latency);
          worst_latency = std::max(worst_latency, latency);
          if (p.under_since) after_crossing.push_back(p.start_t - *p.under_since);
        }
        if (p.truth_close && d > kDistance + kHysteresis) {
          if (!p.satisfied) ++missed;
          p.truth_close = false;
        }
      }
    }
  }
  std::sort(latencies.begin(), latencies.end());
  std::sort(after_crossing.begin(), after_crossing.end());
  auto at = [&after_crossing](double q) {
    return after_crossing.empty() ? 0.0
                                  : after_crossing[static_cast<std::size_t>(
                                        q * static_cast<double>(after_crossing.size() - 1))];
  };
  std::printf(
      "  reported start - the truth's crossing of %.1f m, over %zu approaches: min %.3f s, median "
      "%.3f s, p90 %.3f s, max %.3f s (negative: reported before the truth crossed)\n",
      kDistance, after_crossing.size(), at(0.0), at(0.5), at(0.9), at(1.0));
  std::printf(
      "proximity simulation (demo-warehouse, seed %llu, %.0f s, %zu AGVs, %zu people, 10 Hz "
      "ranges, distance %.1f m, hysteresis %.1f m): %d clear approaches, %d starts, %d ends, %d "
      "missed, %d reported close while apart; latency after the truth came %.1f m under: median "
      "%.3f s, worst %.3f s\n",
      static_cast<unsigned long long>(o.seed), duration, agvs.size(), people.size(), kDistance,
      kHysteresis, approaches, starts, ends, missed, false_close, kMargin,
      latencies.empty() ? 0.0 : latencies[latencies.size() / 2], worst_latency);
  ASSERT_GT(approaches, 0) << "the simulation must bring people near AGVs to test anything";
  EXPECT_EQ(missed, 0);
  EXPECT_EQ(false_close, 0);
  EXPECT_LE(worst_latency, kLatency);
}

}  // namespace
}  // namespace rtls::sim
