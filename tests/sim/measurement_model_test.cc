// The simulated measurement models: ranges, raw TWR intervals, TDOA arrivals and pairs.
#include "sim/measurement_model.h"

#include <gtest/gtest.h>

#include <cmath>
#include <variant>

namespace rtls::sim {
namespace {

using core::Vec3;

constexpr double kDwTick = 1.0 / (128.0 * 499.2e6);

// Four anchors at the corners of a 20 x 20 m room at 3 m; the last one has a 0.1 m antenna bias.
core::Site OpenSite() {
  core::Site site;
  site.bounds_max = core::Vec2(20, 20);
  site.anchors = {{"A", Vec3(0, 0, 3), 0.0},
                  {"B", Vec3(20, 0, 3), 0.0},
                  {"C", Vec3(20, 20, 3), 0.0},
                  {"D", Vec3(0, 20, 3), 0.1}};
  site.radio.range_sigma = 0.05;
  site.radio.tdoa_sigma = 0.08;
  return site;
}

MeasureOptions Clean(ReportType type) {
  MeasureOptions o;
  o.type = type;
  o.dropout = 0.0;
  o.nlos = false;
  return o;
}

TEST(MeasurementModel, RangesAreUnbiasedWithTheSitesSigmaPlusTheAnchorsBias) {
  const core::Site site = OpenSite();
  MeasurementModel model(&site, nullptr, Clean(ReportType::kRanges), 3);
  const Vec3 p(6, 8, 1);
  const int n = 4000;
  double sum[4] = {0, 0, 0, 0};
  double sum2[4] = {0, 0, 0, 0};
  std::vector<SimReport> out;
  for (int i = 0; i < n; ++i) {
    out.clear();
    model.Measure("t1", p, Vec3::Zero(), 0.1 * i, 0, &out);
    ASSERT_EQ(out.size(), 1u);
    const auto& e = std::get<core::RangeEpoch>(out[0].m);
    ASSERT_EQ(e.ranges.size(), 4u);
    for (size_t k = 0; k < 4; ++k) {
      const double err = e.ranges[k].d - (site.anchors[k].pos - p).norm();
      sum[k] += err;
      sum2[k] += err * err;
    }
  }
  for (size_t k = 0; k < 4; ++k) {
    const double mean = sum[k] / n;
    const double sd = std::sqrt(sum2[k] / n - mean * mean);
    // Mean: the bias (0 or 0.1) within 5 standard errors, 5 * 0.05 / sqrt(4000) = 0.004.
    EXPECT_NEAR(mean, site.anchors[k].bias, 0.004) << k;
    // Spread: sigma 0.05 within 5 % (the standard error of a sd estimate is sigma / sqrt(2n), 1.1
    // %).
    EXPECT_NEAR(sd, 0.05, 0.0025) << k;
  }
}

TEST(MeasurementModel, DropsLinksBeyondTheMaximumRangeAndAtTheDropoutRate) {
  const core::Site site = OpenSite();
  MeasureOptions o = Clean(ReportType::kRanges);
  o.max_range = 15.0;  // from (2, 2, 1): A is ~3.5 m away, B and D ~18.2 m, C ~25.5 m
  MeasurementModel far(&site, nullptr, o, 1);
  std::vector<SimReport> out;
  far.Measure("t", Vec3(2, 2, 1), Vec3::Zero(), 0, 0, &out);
  ASSERT_EQ(out.size(), 1u);
  ASSERT_EQ(std::get<core::RangeEpoch>(out[0].m).ranges.size(), 1u);
  EXPECT_EQ(std::get<core::RangeEpoch>(out[0].m).ranges[0].anchor, "A");

  o = Clean(ReportType::kRanges);
  o.dropout = 0.25;
  MeasurementModel lossy(&site, nullptr, o, 2);
  int links = 0;
  const int epochs = 2000;
  out.clear();
  for (int i = 0; i < epochs; ++i) lossy.Measure("t", Vec3(10, 10, 1), Vec3::Zero(), i, 0, &out);
  for (const SimReport& r : out)
    links += static_cast<int>(std::get<core::RangeEpoch>(r.m).ranges.size());
  // 8000 links kept with probability 0.75: 6000, standard deviation sqrt(8000 * .75 * .25) = 39.
  EXPECT_NEAR(links, 6000, 200);
}

// One shelf between the tag and anchor A only.
core::Site ShelfSite() {
  core::Site site = OpenSite();
  site.shelves.push_back({"S", {{3, 3}, {5, 3}, {5, 5}, {3, 5}}, 2.5});
  return site;
}

TEST(MeasurementModel, AddsAPositiveNlosBiasWhereAShelfBlocksTheLink) {
  const core::Site site = ShelfSite();
  const core::LosIndex los(site);
  MeasureOptions o = Clean(ReportType::kRanges);
  o.nlos = true;
  o.nlos_model = NlosModel::kUniform;  // the shelf as a wall (the rack model is tested below)
  MeasurementModel model(&site, &los, o, 9);
  const Vec3 p(6, 6, 1);  // A at (0, 0, 3) looks at it through the shelf; B, C, D do not
  const int n = 3000;
  double bias_a = 0.0;
  int hints_a = 0;
  int hints_los = 0;
  std::vector<SimReport> out;
  for (int i = 0; i < n; ++i) {
    out.clear();
    model.Measure("t", p, Vec3::Zero(), i, 0, &out);
    ASSERT_EQ(out[0].nlos_anchors, std::vector<std::string>{"A"});
    const auto& e = std::get<core::RangeEpoch>(out[0].m);
    bias_a += e.ranges[0].d - (site.anchors[0].pos - p).norm();
    hints_a += *e.ranges[0].rssi - *e.ranges[0].fp_rssi > 6.0 ? 1 : 0;
    hints_los += *e.ranges[1].rssi - *e.ranges[1].fp_rssi > 6.0 ? 1 : 0;
  }
  // Mean NLOS bias: exponential mean 0.4 plus E|N(0, 0.1)| = 0.1 * sqrt(2 / pi) = 0.0798: 0.48;
  // the exponential's standard error is 0.4 / sqrt(3000) = 0.007.
  EXPECT_NEAR(bias_a / n, 0.48, 0.03);
  // The hint shows on 70 % of NLOS links and 3 % of LOS ones.
  EXPECT_NEAR(hints_a / static_cast<double>(n), 0.7, 0.04);
  EXPECT_NEAR(hints_los / static_cast<double>(n), 0.03, 0.015);
}

// Asymmetric double-sided TWR: ToF = (ra rb - da db) / (ra + rb + da + db).
double AdsDistance(const core::TwrExchange& x) {
  const double s = x.unit == core::TimeUnit::kDwTicks ? kDwTick : 1.0;
  const double ra = x.ra * s, db = x.db * s, rb = *x.rb * s, da = *x.da * s;
  return core::kSpeedOfLight * (ra * rb - da * db) / (ra + rb + da + db);
}

// Racks 1 m deep (x) and 10 m long (y), 5 m high, in a row along x with 1 m gaps, between a tag at
// the origin's side and anchor A; B, C, D see the tag in the clear.
core::Site RackRowSite(int racks) {
  core::Site site = OpenSite();
  site.anchors[0].pos = Vec3(-10, 5, 1);
  for (int k = 0; k < racks; ++k) {
    const double x0 = -8.0 + 2.0 * k;
    site.shelves.push_back(
        {"R" + std::to_string(k), {{x0, 0}, {x0 + 1, 0}, {x0 + 1, 10}, {x0, 10}}, 5.0});
  }
  return site;
}

struct RackStats {
  double bias = 0.0;     // mean excess of anchor A's range, m
  double blocked = 0.0;  // share of epochs with A's direct path lost
};

RackStats MeasureThroughRacks(const core::Site& site, const Vec3& p, int n) {
  const core::LosIndex los(site);
  MeasureOptions o = Clean(ReportType::kRanges);
  o.nlos = true;
  o.rssi = false;
  MeasurementModel model(&site, &los, o, 11);
  RackStats s;
  std::vector<SimReport> out;
  for (int i = 0; i < n; ++i) {
    out.clear();
    model.Measure("t", p, Vec3::Zero(), i, 0, &out);
    const auto& e = std::get<core::RangeEpoch>(out[0].m);
    EXPECT_EQ(e.ranges[0].anchor, "A");
    s.bias += e.ranges[0].d - (site.anchors[0].pos - p).norm();
    s.blocked += out[0].blocked_anchors.empty() ? 0.0 : 1.0;
  }
  s.bias /= n;
  s.blocked /= n;
  return s;
}

TEST(MeasurementModel, ARackLosesTheDirectPathByTheLengthOfGoodsCrossed) {
  // Straight through one rack at 1 m: 1 m of goods, P(lost) = 1 - exp(-1 / 1.5) = 0.487; mean
  // excess = P(lost) * (0.4 + 0.1 * sqrt(2 / pi)) + (1 - P) * (0.1 * 1 + 0.02 * sqrt(2 / pi))
  // = 0.487 * 0.4798 + 0.513 * 0.1160 = 0.293 m.
  const int n = 6000;
  const RackStats one = MeasureThroughRacks(RackRowSite(1), Vec3(0, 5, 1), n);
  EXPECT_NEAR(one.blocked, 0.487, 0.03);
  EXPECT_NEAR(one.bias, 0.293, 0.03);
  // Three racks: P(no rack hides the path) = exp(-3 / 1.5) = 0.135, and the excess adds up.
  const RackStats three = MeasureThroughRacks(RackRowSite(3), Vec3(0, 5, 1), n);
  EXPECT_NEAR(three.blocked, 1.0 - std::exp(-2.0), 0.03);
  EXPECT_GT(three.bias, 2.5 * one.bias);
}

TEST(MeasurementModel, ALinkOverARacksTopLayerIsNearlyUnbiased) {
  core::Site site = RackRowSite(1);
  // A at (-10, 5, 6), the tag at (0, 5, 1.5): z = 6 - 4.5 (x + 10) / 10 is 5.1 m at the rack's near
  // face (x = -8) and 4.65 m at its far face (x = -7): through the top 0.5 m only.
  site.anchors[0].pos = Vec3(-10, 5, 6);
  const RackStats top = MeasureThroughRacks(site, Vec3(0, 5, 1.5), 3000);
  EXPECT_EQ(top.blocked, 0.0);
  // Only the half-normal spread of 0.02 m: mean 0.016 m.
  EXPECT_NEAR(top.bias, 0.016, 0.004);
}

TEST(MeasurementModel, ATagRangesWithItsStrongestAnchorsFirst) {
  core::Site site = RackRowSite(1);
  site.anchors.push_back({"E", Vec3(10, 10, 3), 0.0});
  site.anchors.push_back({"F", Vec3(5, 0, 3), 0.0});
  site.anchors.push_back({"G", Vec3(0, -5, 3), 0.0});
  const core::LosIndex los(site);
  MeasureOptions o = Clean(ReportType::kRanges);
  o.nlos = true;
  o.max_links = 4;
  MeasurementModel model(&site, &los, o, 5);
  std::vector<SimReport> out;
  for (int i = 0; i < 200; ++i) {
    out.clear();
    model.Measure("t", Vec3(0, 5, 1), Vec3::Zero(), i, 0, &out);
    const auto& e = std::get<core::RangeEpoch>(out[0].m);
    // A (10 m, through 1 m of goods: as weak as 10 e^(1 / 1.5) = 19.5 m in the clear, or 38 m with
    // its direct path lost) ranks behind F, G, E and D in the clear (7.3, 10.2, 11.4, 15.1 m).
    ASSERT_EQ(e.ranges.size(), 4u);
    for (const core::Range& r : e.ranges) EXPECT_NE(r.anchor, "A");
  }
}

TEST(MeasurementModel, TwrIntervalsGiveBackTheDistanceWithTheAsymmetricFormula) {
  const core::Site site = OpenSite();
  MeasureOptions o = Clean(ReportType::kTwr);
  o.range_sigma = 0.0;  // no ranging noise: what is left is the clocks' and the ticks' error
  o.crystal_ppm = 20.0;
  const Vec3 p(6, 8, 1);
  for (core::TimeUnit unit : {core::TimeUnit::kSeconds, core::TimeUnit::kDwTicks}) {
    o.twr_unit = unit;
    MeasurementModel model(&site, nullptr, o, 5);
    std::vector<SimReport> out;
    model.Measure("tag-1", p, Vec3::Zero(), 100.0, 0, &out);
    ASSERT_EQ(out.size(), 4u);  // one exchange per anchor, all with the same t
    for (size_t k = 0; k < 4; ++k) {
      const auto& x = std::get<core::TwrExchange>(out[k].m);
      EXPECT_EQ(x.t, 100.0);
      EXPECT_EQ(x.anchor, site.anchors[k].id);
      const double truth = (site.anchors[k].pos - p).norm() + site.anchors[k].bias;
      // Seconds: the formula's clock error is ~ tof * ppm, 1e-5 * 20 m = 0.2 mm. Ticks: rounding
      // each interval to 15.65 ps (4.7 mm of light travel) leaves a few mm.
      const double tol = unit == core::TimeUnit::kSeconds ? 1e-3 : 6e-3;
      EXPECT_NEAR(AdsDistance(x), truth, tol) << k;
    }
  }
}

TEST(MeasurementModel, SingleSidedTwrDriftsWithTheReplyDelayAsThePaperDerives) {
  const core::Site site = OpenSite();
  MeasureOptions o = Clean(ReportType::kTwr);
  o.range_sigma = 0.0;
  o.twr_unit = core::TimeUnit::kSeconds;
  o.twr_single_sided = true;
  o.reply_jitter = 0.0;
  MeasurementModel model(&site, nullptr, o, 5);
  const Vec3 p(6, 8, 1);
  std::vector<SimReport> out;
  model.Measure("tag-1", p, Vec3::Zero(), 0.0, 0, &out);
  ASSERT_EQ(out.size(), 4u);
  const double et = model.TagClockOffset("tag-1");
  for (size_t k = 0; k < 4; ++k) {
    const auto& x = std::get<core::TwrExchange>(out[k].m);
    EXPECT_FALSE(x.rb.has_value());
    const double ea = model.AnchorClockOffset(static_cast<int>(k));
    const double d = (site.anchors[k].pos - p).norm() + site.anchors[k].bias;
    const double tof = d / core::kSpeedOfLight;
    // ToF_ss = (ra - db) / 2 = ((1 + et)(2 tof + Db) - (1 + ea) Db) / 2 = (1 + et) tof + Db (et -
    // ea) / 2: the error grows with the reply delay Db (0.5 * T2 * (e_BS - e_MS) in the paper's
    // words).
    const double expected = (1.0 + et) * tof + o.reply_delay * (et - ea) / 2.0;
    EXPECT_NEAR((x.ra - x.db) / 2.0, expected, 1e-15) << k;
  }
  // Distinct devices have distinct offsets within +-10 ppm.
  EXPECT_NE(model.AnchorClockOffset(0), model.AnchorClockOffset(1));
  EXPECT_LE(std::abs(et), 10e-6);
}

TEST(MeasurementModel, TdoaArrivalDifferencesAreRangeDifferencesWithTheSitesSigma) {
  const core::Site site = OpenSite();
  MeasurementModel model(&site, nullptr, Clean(ReportType::kTdoaArrivals), 11);
  const Vec3 p(6, 8, 1);
  const double true_dd = (site.anchors[1].pos - p).norm() - (site.anchors[0].pos - p).norm();
  const int n = 4000;
  double sum = 0.0;
  double sum2 = 0.0;
  std::vector<SimReport> out;
  for (int i = 0; i < n; ++i) {
    out.clear();
    // A large absolute time: the arrivals stay small numbers (the emission time wraps).
    model.Measure("t", p, Vec3::Zero(), 1765600000.0 + 0.1 * i, static_cast<std::uint32_t>(i),
                  &out);
    const auto& b = std::get<core::TdoaBlink>(out[0].m);
    ASSERT_EQ(b.arrivals.size(), 4u);
    EXPECT_EQ(*b.seq, static_cast<std::uint32_t>(i));
    EXPECT_LT(b.arrivals[0].toa, 101.0);
    const double dd = core::kSpeedOfLight * (b.arrivals[1].toa - b.arrivals[0].toa) - true_dd;
    sum += dd;
    sum2 += dd * dd;
  }
  const double mean = sum / n;
  // Each arrival has sigma 0.08 / sqrt 2, so a difference has 0.08.
  EXPECT_NEAR(mean, 0.0, 0.006);
  EXPECT_NEAR(std::sqrt(sum2 / n - mean * mean), 0.08, 0.005);
}

TEST(MeasurementModel, TdoaPairsAreDifferencesToTheNearestAnchor) {
  const core::Site site = OpenSite();
  MeasureOptions o = Clean(ReportType::kTdoaPairs);
  o.tdoa_sigma = 0.0;
  MeasurementModel model(&site, nullptr, o, 11);
  const Vec3 p(15, 4, 1);  // nearest anchor: B at (20, 0)
  std::vector<SimReport> out;
  model.Measure("t", p, Vec3::Zero(), 0, 0, &out);
  const auto& b = std::get<core::TdoaBlink>(out[0].m);
  ASSERT_EQ(b.pairs.size(), 3u);
  for (const core::TdoaPair& pr : b.pairs) {
    EXPECT_EQ(pr.a, "B");
    const int ib = site.AnchorIndex(pr.b);
    const double expected = (site.anchors[static_cast<size_t>(ib)].pos - p).norm() +
                            site.anchors[static_cast<size_t>(ib)].bias -
                            (site.anchors[1].pos - p).norm();
    EXPECT_NEAR(pr.dd, expected, 1e-9) << pr.b;
  }
}

TEST(MeasurementModel, TheSameSeedGivesTheSameNumbers) {
  const core::Site site = OpenSite();
  MeasurementModel a(&site, nullptr, MeasureOptions(), 77);
  MeasurementModel b(&site, nullptr, MeasureOptions(), 77);
  MeasurementModel c(&site, nullptr, MeasureOptions(), 78);
  std::vector<SimReport> ra, rb, rc;
  for (int i = 0; i < 50; ++i) {
    a.Measure("t", Vec3(5, 5, 1), Vec3::Zero(), i, 0, &ra);
    b.Measure("t", Vec3(5, 5, 1), Vec3::Zero(), i, 0, &rb);
    c.Measure("t", Vec3(5, 5, 1), Vec3::Zero(), i, 0, &rc);
  }
  ASSERT_EQ(ra.size(), rb.size());
  bool differs = ra.size() != rc.size();
  for (size_t i = 0; i < ra.size(); ++i) {
    const auto& ea = std::get<core::RangeEpoch>(ra[i].m);
    const auto& eb = std::get<core::RangeEpoch>(rb[i].m);
    ASSERT_EQ(ea.ranges.size(), eb.ranges.size());
    for (size_t k = 0; k < ea.ranges.size(); ++k) EXPECT_EQ(ea.ranges[k].d, eb.ranges[k].d);
    if (!differs && i < rc.size()) {
      const auto& ec = std::get<core::RangeEpoch>(rc[i].m);
      differs = ec.ranges.size() != ea.ranges.size() || ec.ranges[0].d != ea.ranges[0].d;
    }
  }
  EXPECT_TRUE(differs);
}

TEST(SamplePath, WalksThePolylineAtTheSpeedAndEndsOnTheLastVertex) {
  // 3 m east then 4 m north at 0.5 m/s, sampled at 2 Hz: a sample every 0.25 m; 7 m take 14 s,
  // so samples at t = 0, 0.5, ..., 14: 29 of them.
  const std::vector<Vec3> path = {{0, 0, 1}, {3, 0, 1}, {3, 4, 1}};
  const auto s = SamplePath(path, 0.5, 2.0, 10.0);
  ASSERT_EQ(s.size(), 29u);
  EXPECT_DOUBLE_EQ(s[0].t, 10.0);
  EXPECT_EQ(s[0].pos, Vec3(0, 0, 1));
  EXPECT_NEAR((s[4].pos - Vec3(1, 0, 1)).norm(), 0.0, 1e-12);  // t 2 s: 1 m
  EXPECT_NEAR((s[4].vel - Vec3(0.5, 0, 0)).norm(), 0.0, 1e-12);
  EXPECT_NEAR((s[16].pos - Vec3(3, 1, 1)).norm(), 0.0, 1e-12);  // t 8 s: 4 m, 1 m up the leg
  EXPECT_NEAR((s[16].vel - Vec3(0, 0.5, 0)).norm(), 0.0, 1e-12);
  EXPECT_EQ(s.back().pos, Vec3(3, 4, 1));
  EXPECT_DOUBLE_EQ(s.back().t, 24.0);
}

TEST(SampleStatic, RepeatsThePointAtTheRate) {
  const auto s = SampleStatic(Vec3(1, 2, 3), 3.0, 10.0, 5.0);
  ASSERT_EQ(s.size(), 30u);
  EXPECT_DOUBLE_EQ(s[29].t, 7.9);
  EXPECT_EQ(s[29].pos, Vec3(1, 2, 3));
}

TEST(AislePath, LiftsAnAislesCentreLineToAHeight) {
  const core::Aisle a{"A", {{0, 0}, {5, 0}}, 2.0};
  const auto p = AislePath(a, 1.2, true);
  ASSERT_EQ(p.size(), 2u);
  EXPECT_EQ(p[0], Vec3(5, 0, 1.2));
  EXPECT_EQ(p[1], Vec3(0, 0, 1.2));
}

}  // namespace
}  // namespace rtls::sim
