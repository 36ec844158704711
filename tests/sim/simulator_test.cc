// The simulator: motion of each kind of tag, report timing, determinism.
#include "sim/simulator.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <sstream>
#include <variant>

#include "core/site_geometry.h"
#include "test_util.h"

namespace rtls::sim {
namespace {

using core::TagKind;
using core::Vec2;
using core::Vec3;

core::Site LoadSite(const std::string& name) {
  std::ifstream in(rtls::testing::SourceFile("config/" + name));
  std::ostringstream s;
  s << in.rdbuf();
  core::Site site;
  const core::Status st = core::ParseSite(s.str(), &site);
  EXPECT_TRUE(st.ok()) << st.message();
  return site;
}

// A flat text of a report stream, to compare streams exactly.
std::string Dump(const std::vector<SimReport>& reports) {
  std::ostringstream o;
  o.precision(17);
  for (const SimReport& r : reports) {
    o << r.tag << ' ' << r.t << ' ' << r.true_pos.transpose() << ' ' << r.m.index();
    if (const auto* e = std::get_if<core::RangeEpoch>(&r.m)) {
      for (const auto& g : e->ranges)
        o << ' ' << g.anchor << ':' << g.d << ':' << g.rssi.value_or(0);
    } else if (const auto* x = std::get_if<core::TwrExchange>(&r.m)) {
      o << ' ' << x->anchor << ' ' << x->ra << ' ' << x->db << ' ' << x->rb.value_or(0) << ' '
        << x->da.value_or(0);
    } else if (const auto* b = std::get_if<core::TdoaBlink>(&r.m)) {
      for (const auto& a : b->arrivals) o << ' ' << a.anchor << ':' << a.toa;
    }
    for (const auto& n : r.nlos_anchors) o << " nlos:" << n;
    o << '\n';
  }
  return o.str();
}

SimOptions Options(std::uint64_t seed, double duration) {
  SimOptions o;
  o.seed = seed;
  o.start_time = 1765600000.0;
  o.duration = duration;
  o.rate_hz = 5.0;
  return o;
}

TEST(Simulator, TheSameSeedGivesTheSameStreamHoweverStepIsCalled) {
  const core::Site site = LoadSite("agri-warehouse.json");
  const SimOptions o = Options(3, 20.0);
  Simulator one(site, o);
  Simulator many(site, o);
  std::vector<SimReport> a;
  std::vector<SimReport> b;
  one.Step(o.start_time + 20.0, &a);
  for (double t = o.start_time; t <= o.start_time + 20.0 + 1e-9; t += 0.037) many.Step(t, &b);
  many.Step(o.start_time + 20.0, &b);
  ASSERT_FALSE(a.empty());
  EXPECT_EQ(Dump(a), Dump(b));
  // Another seed gives another stream.
  Simulator other(site, Options(4, 20.0));
  std::vector<SimReport> c;
  other.Step(o.start_time + 20.0, &c);
  EXPECT_NE(Dump(a), Dump(c));
}

TEST(Simulator, AppendsReportsInTimeOrderWithinEachStepAndStopsAtTheDuration) {
  const core::Site site = LoadSite("agri-warehouse.json");
  const SimOptions o = Options(1, 10.0);
  Simulator sim(site, o);
  std::vector<SimReport> out;
  double last = o.start_time;
  for (int k = 1; k <= 15; ++k) {
    const size_t before = out.size();
    const double t = o.start_time + k;
    sim.Step(t, &out);
    for (size_t i = before; i < out.size(); ++i) {
      EXPECT_GT(out[i].t, last - 1e-12);
      EXPECT_LE(out[i].t, t);
      EXPECT_LE(out[i].t, o.start_time + 10.0);
      if (i > before) {
        EXPECT_GE(out[i].t, out[i - 1].t);
      }
    }
    last = t;
  }
  EXPECT_EQ(sim.now(), o.start_time + 15);
  // Every tag reports at 5 Hz for 10 s: 50 epochs each (one epoch per report in ranges mode, minus
  // the rare epoch whose every link dropped out).
  std::map<std::string, int> per_tag;
  for (const SimReport& r : out) ++per_tag[r.tag];
  EXPECT_EQ(per_tag.size(), site.tags.size());
  for (const auto& [tag, n] : per_tag) EXPECT_NEAR(n, 50, 1) << tag;
  // A step backwards or to the same time adds nothing.
  const size_t n = out.size();
  sim.Step(o.start_time + 3, &out);
  EXPECT_EQ(out.size(), n);
}

TEST(Simulator, ReferenceTagsStandOnTheirSurveyedPoints) {
  const core::Site site = LoadSite("agri-warehouse.json");
  Simulator sim(site, Options(1, 5.0));
  std::vector<SimReport> out;
  sim.Step(sim.options().start_time + 5.0, &out);
  int seen = 0;
  for (const SimReport& r : out) {
    const core::TagInfo* info = site.FindTag(r.tag);
    if (info->kind != TagKind::kReference) continue;
    EXPECT_EQ(r.true_pos, *info->pos);
    EXPECT_EQ(r.true_vel, Vec3::Zero());
    ++seen;
  }
  EXPECT_GT(seen, 0);
}

TEST(Simulator, AgvsDriveAlongTheAislesWithinTheirSpeedLimits) {
  const core::Site site = LoadSite("demo-warehouse.json");
  SimOptions o = Options(5, 300.0);
  o.rate_hz = 2.0;
  for (const core::TagInfo& t : site.tags) {
    if (t.kind == TagKind::kAgv) o.tags.push_back(t.id);
  }
  Simulator sim(site, o);
  std::vector<SimReport> out;
  sim.Step(o.start_time + 300.0, &out);
  std::map<std::string, double> travelled;
  std::map<std::string, Vec3> last;
  int stopped = 0;
  int on_lane = 0;
  for (const SimReport& r : out) {
    const Vec2 p = r.true_pos.head<2>();
    // Each position is within some aisle's width (5 cm of slack where a turn cuts a corner).
    core::LaneQuery q;
    q.max_outside = 0.05;
    if (core::NearestLane(site, p, q).aisle != nullptr) ++on_lane;
    EXPECT_LE(r.true_vel.norm(), o.motion.agv_max_speed + 1e-9);
    EXPECT_DOUBLE_EQ(r.true_pos.z(), 0.6);  // the AGVs' tag height in the site file
    if (r.true_vel.norm() < 1e-9) ++stopped;
    if (last.count(r.tag)) travelled[r.tag] += (r.true_pos - last[r.tag]).norm();
    last[r.tag] = r.true_pos;
  }
  EXPECT_EQ(on_lane, static_cast<int>(out.size()));
  ASSERT_EQ(travelled.size(), 10u);
  for (const auto& [tag, d] : travelled) {
    // 300 s at 0.5-2 m/s with stops: well over 50 m, and never more than 2 m/s allows.
    EXPECT_GT(d, 50.0) << tag;
    EXPECT_LT(d, 600.0 + 1e-6) << tag;
  }
  EXPECT_GT(stopped, 0) << "AGVs stop now and then";
  // The truth table follows the latest report of each tag.
  for (const TruthState& ts : sim.truth()) EXPECT_EQ(ts.pos, last[ts.tag]) << ts.tag;
}

TEST(Simulator, ItemsWaitBesideAShelfAndPeopleStayOutOfTheShelves) {
  core::Site site = LoadSite("demo-warehouse.json");
  SimOptions o = Options(2, 120.0);
  o.rate_hz = 1.0;
  // A move every 5 min on average (200 items: ~80 moves in two minutes), each a carry of ~30 s.
  o.motion.item_move_rate = 1.0 / 300.0;
  for (const core::TagInfo& t : site.tags) {
    if (t.kind == TagKind::kItem || t.kind == TagKind::kPerson) o.tags.push_back(t.id);
  }
  Simulator sim(site, o);
  std::vector<SimReport> out;
  sim.Step(o.start_time + 120.0, &out);
  int moving_items = 0;
  int item_reports = 0;
  for (const SimReport& r : out) {
    const core::TagInfo* info = site.FindTag(r.tag);
    const Vec2 p = r.true_pos.head<2>();
    for (const core::Shelf& s : site.shelves) {
      ASSERT_FALSE(core::PointInPolygon(s.polygon, p) && info->kind == TagKind::kPerson)
          << r.tag << " walks through " << s.id;
    }
    if (info->kind != TagKind::kItem) continue;
    ++item_reports;
    if (r.true_vel.norm() > 0.0) {
      ++moving_items;
    } else {
      // Standing: 0.15 m off a shelf face.
      EXPECT_NEAR(core::NearestShelf(site, p).distance, 0.15, 0.01) << r.tag;
    }
  }
  EXPECT_GT(item_reports, 0);
  EXPECT_GT(moving_items, 0);
  EXPECT_LT(moving_items, item_reports / 4) << "items stand still most of the time";
}

TEST(Simulator, MarksTheLinksThatShelvesBlock) {
  const core::Site site = LoadSite("agri-warehouse.json");
  const core::LosIndex los(site);
  Simulator sim(site, Options(8, 30.0));
  std::vector<SimReport> out;
  sim.Step(sim.options().start_time + 30.0, &out);
  int links = 0;
  int nlos = 0;
  for (const SimReport& r : out) {
    const auto& e = std::get<core::RangeEpoch>(r.m);
    for (const core::Range& g : e.ranges) {
      const auto& a = site.anchors[static_cast<size_t>(site.AnchorIndex(g.anchor))];
      const bool blocked = los.Blocked(a.pos, r.true_pos);
      const bool marked =
          std::find(r.nlos_anchors.begin(), r.nlos_anchors.end(), g.anchor) != r.nlos_anchors.end();
      EXPECT_EQ(blocked, marked);
      ++links;
      nlos += marked ? 1 : 0;
    }
  }
  EXPECT_GT(nlos, 0);
  EXPECT_LT(nlos, links);
}

TEST(Simulator, FollowsTheSitesRadioModeOrTheChosenReportType) {
  const core::Site greenhouse = LoadSite("greenhouse.json");
  Simulator tdoa(greenhouse, Options(1, 2.0));
  std::vector<SimReport> out;
  tdoa.Step(tdoa.options().start_time + 2.0, &out);
  ASSERT_FALSE(out.empty());
  for (const SimReport& r : out) EXPECT_TRUE(std::holds_alternative<core::TdoaBlink>(r.m));

  const core::Site site = LoadSite("agri-warehouse.json");
  SimOptions o = Options(1, 2.0);
  o.measure.type = ReportType::kTwr;
  Simulator twr(site, o);
  out.clear();
  twr.Step(o.start_time + 2.0, &out);
  ASSERT_FALSE(out.empty());
  // One exchange per anchor and epoch, with the epoch's t shared.
  std::map<std::pair<std::string, double>, int> per_epoch;
  for (const SimReport& r : out) {
    ASSERT_TRUE(std::holds_alternative<core::TwrExchange>(r.m));
    ++per_epoch[{r.tag, r.t}];
  }
  for (const auto& [key, n] : per_epoch) EXPECT_LE(n, 3);
}

TEST(Simulator, HandlesThousandsOfSyntheticTags) {
  core::Site site = LoadSite("demo-warehouse.json");
  AddSyntheticTags(&site, TagKind::kAgv, 1000, "sim-agv-");
  AddSyntheticTags(&site, TagKind::kReference, 10, "sim-ref-");
  EXPECT_EQ(site.FindTag("sim-agv-00001")->kind, TagKind::kAgv);
  ASSERT_NE(site.FindTag("sim-ref-00010"), nullptr);
  EXPECT_TRUE(site.FindTag("sim-ref-00010")->pos.has_value());
  EXPECT_TRUE(core::ValidateSite(site).ok());
  SimOptions o = Options(1, -1.0);
  o.rate_hz = 10.0;
  Simulator sim(site, o);
  std::vector<SimReport> out;
  out.reserve(20000);
  sim.Step(o.start_time + 1.0, &out);
  // 1232 tags at 10 Hz for 1 s: about 12 320 epochs.
  EXPECT_NEAR(static_cast<double>(out.size()), 12320.0, 200.0);
  EXPECT_EQ(sim.truth().size(), site.tags.size());
}

}  // namespace
}  // namespace rtls::sim
