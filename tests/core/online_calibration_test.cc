// Online per-anchor range biases from reference tags (core/online_calibration.h), alone on
// seeded samples and through the Engine: a reference tag learns the anchors' biases, and with
// `apply` another tag's fixes lose them.
#include "core/online_calibration.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "core/engine.h"

namespace rtls::core {
namespace {

OnlineCalibrationOptions Options() {
  OnlineCalibrationOptions o;
  o.apply = true;
  return o;
}

TEST(OnlineCalibration, LearnsAConstantBiasWithinItsSigma) {
  // 500 samples 0.1 s apart (50 s, against a 300 s time constant: the weights stay within
  // exp(-50/300) = 0.85 of each other), noise 5 cm: the standard error is about
  // 0.05 / sqrt(500) = 2.2 mm.
  OnlineCalibration cal(2, Options());
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0.0, 0.05);
  for (int k = 0; k < 500; ++k) cal.Observe(0, 0.2 + noise(rng), 0.1 * k);
  const AnchorBiasEstimate e = cal.Estimate(0);
  EXPECT_EQ(e.samples, 500);
  EXPECT_NEAR(e.sigma, 0.05 / std::sqrt(500.0), 0.001);
  EXPECT_NEAR(e.bias, 0.2, 4.0 * e.sigma);
  EXPECT_TRUE(e.applied);
  EXPECT_DOUBLE_EQ(cal.Correction(0), e.bias);
  // Anchor 1 saw nothing: no correction, no figures.
  EXPECT_EQ(cal.Estimate(1).samples, 0);
  EXPECT_EQ(cal.Correction(1), 0.0);
}

TEST(OnlineCalibration, FollowsADriftWithItsTimeConstantsLag) {
  // The bias ramps at r = 0.3 m / 600 s = 0.5 mm/s, one sample a second, tau 60 s. An exponential
  // mean of a ramp lags it by r * tau (with samples 1 s apart, r / (1 - exp(-1/60)) - r = r * 59.5
  // s): at 600 s it reads 0.30 - 0.0298 = 0.270 m.
  OnlineCalibrationOptions o = Options();
  o.time_constant_s = 60.0;
  OnlineCalibration cal(1, o);
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0.0, 0.02);
  const double rate = 0.3 / 600.0;
  for (int k = 0; k <= 600; ++k) cal.Observe(0, rate * k + noise(rng), k);
  EXPECT_NEAR(cal.Estimate(0).bias, 0.3 - rate * 59.5, 0.01);
}

TEST(OnlineCalibration, TheGateKeepsNlosSamplesOutOnceWarm) {
  // Every 10th sample 1 m long (a reference range through a rack): beyond the 0.5 m gate once the
  // first 50 samples are in, so the estimate stays at the clean 0.1 m.
  OnlineCalibration cal(1, Options());
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.03);
  int long_ones = 0;
  for (int k = 0; k < 1000; ++k) {
    const bool nlos = k >= 60 && k % 10 == 0;
    long_ones += nlos ? 1 : 0;
    cal.Observe(0, 0.1 + noise(rng) + (nlos ? 1.0 : 0.0), 0.1 * k);
  }
  const AnchorBiasEstimate e = cal.Estimate(0);
  EXPECT_EQ(e.gated, long_ones);
  EXPECT_EQ(e.samples, 1000 - long_ones);
  EXPECT_NEAR(e.bias, 0.1, 0.005);
}

TEST(OnlineCalibration, NoCorrectionBeforeMinSamplesOrWithoutApply) {
  OnlineCalibration on(1, Options());
  OnlineCalibrationOptions off_options = Options();
  off_options.apply = false;
  OnlineCalibration off(1, off_options);
  for (int k = 0; k < 49; ++k) {
    on.Observe(0, 0.25, k);
    off.Observe(0, 0.25, k);
  }
  EXPECT_EQ(on.Correction(0), 0.0);  // 49 < min_samples 50
  EXPECT_FALSE(on.Estimate(0).applied);
  on.Observe(0, 0.25, 49);
  off.Observe(0, 0.25, 49);
  EXPECT_DOUBLE_EQ(on.Correction(0), 0.25);
  EXPECT_EQ(off.Correction(0), 0.0);
  EXPECT_DOUBLE_EQ(off.Estimate(0).bias, 0.25);  // learnt and shown, not applied
  EXPECT_FALSE(off.Estimate(0).applied);
}

TEST(OnlineCalibration, HistoryIsSpacedAndBounded) {
  OnlineCalibrationOptions o = Options();
  o.history_interval_s = 10.0;
  o.history_len = 5;
  OnlineCalibration cal(1, o);
  for (int k = 0; k < 100; ++k) cal.Observe(0, 0.1, k);
  const std::vector<CalibrationPoint> h = cal.Estimate(0).history;
  ASSERT_EQ(h.size(), 5u);  // points at 0, 10, ..., 90: the newest 5
  EXPECT_DOUBLE_EQ(h.front().t, 50.0);
  EXPECT_DOUBLE_EQ(h.back().t, 90.0);
  EXPECT_EQ(h.back().samples, 91);
  for (std::size_t i = 1; i < h.size(); ++i) EXPECT_GE(h[i].t - h[i - 1].t, 10.0);
}

TEST(OnlineCalibration, OptionsNameTheBadValue) {
  OnlineCalibrationOptions o;
  std::string why;
  EXPECT_TRUE(o.Valid(&why));
  o.time_constant_s = 0.0;
  EXPECT_FALSE(o.Valid(&why));
  EXPECT_EQ(why.rfind("time_constant_s", 0), 0u) << why;
  o = {};
  o.gate_m = -1.0;
  EXPECT_FALSE(o.Valid(&why));
  EXPECT_EQ(why.rfind("gate_m", 0), 0u) << why;
}

// A 20 x 20 m floor, four anchors at 3 m whose ranges run long by their bias, a reference tag at
// (5, 5) and a tag at (12, 8), both at 1 m.
Site Floor() {
  Site s;
  s.name = "floor";
  s.bounds_max = Vec2(20, 20);
  const double xy[4][2] = {{0, 0}, {20, 0}, {20, 20}, {0, 20}};
  for (int i = 0; i < 4; ++i) {
    s.anchors.push_back({"A" + std::to_string(i), Vec3(xy[i][0], xy[i][1], 3.0), 0.0});
  }
  s.tags.push_back({"ref", TagKind::kReference, 1.0, Vec3(5, 5, 1.0)});
  s.tags.push_back({"probe", TagKind::kUnknown, 1.0, std::nullopt});
  s.radio.range_sigma = 0.05;
  return s;
}
constexpr double kBias[4] = {0.30, 0.10, -0.10, 0.20};

RangeEpoch Ranges(const Site& site, const std::string& tag, const Vec3& p, double t) {
  RangeEpoch e;
  e.tag = tag;
  e.t = t;
  for (std::size_t j = 0; j < site.anchors.size(); ++j) {
    e.ranges.push_back({site.anchors[j].id, (site.anchors[j].pos - p).norm() + kBias[j]});
  }
  return e;
}

double ProbeError(bool apply) {
  EngineOptions options;
  options.tracking = false;
  options.calibration.apply = apply;
  const Site site = Floor();
  Engine engine(site, options);
  EngineOutput out;
  for (int k = 0; k < 100; ++k) {
    EXPECT_TRUE(engine.Push(Ranges(site, "ref", Vec3(5, 5, 1), k), k, &out).ok());
  }
  const std::vector<AnchorBiasEstimate> learnt = engine.Calibration();
  EXPECT_EQ(learnt.size(), 4u);
  for (std::size_t j = 0; j < learnt.size(); ++j) {
    // Exact ranges apart from the bias: learnt to rounding, applied or not.
    EXPECT_NEAR(learnt[j].bias, kBias[j], 1e-9) << "anchor " << j;
    EXPECT_EQ(learnt[j].samples, 100);
    EXPECT_EQ(learnt[j].applied, apply);
  }
  out = {};
  EXPECT_TRUE(engine.Push(Ranges(site, "probe", Vec3(12, 8, 1), 100), 100, &out).ok());
  EXPECT_EQ(out.fixes.size(), 1u);
  if (out.fixes.empty()) return 1e9;
  return (out.fixes.back().pos - Vec3(12, 8, 1)).head<2>().norm();
}

TEST(OnlineCalibration, TheEngineLearnsFromReferenceTagsAndAppliesOnlyWhenSet) {
  // Biases of +-0.1-0.3 m move the probe's fix by decimetres; learnt exactly from the reference,
  // they leave nothing to correct.
  const double off = ProbeError(false);
  const double on = ProbeError(true);
  EXPECT_GT(off, 0.05);
  EXPECT_LT(on, 0.005);
}

TEST(OnlineCalibration, TheEngineCarriesKeptAnchorsOverToANewSite) {
  EngineOptions options;
  options.tracking = false;
  options.calibration.apply = true;
  const Site site = Floor();
  Engine old_engine(site, options);
  EngineOutput out;
  for (int k = 0; k < 60; ++k) {
    ASSERT_TRUE(old_engine.Push(Ranges(site, "ref", Vec3(5, 5, 1), k), k, &out).ok());
  }
  // The new site moves A2 and adds A4: A0, A1 and A3 keep what they learnt, A2 and A4 start again.
  Site next = site;
  next.anchors[2].pos = Vec3(19.5, 20.0, 3.0);
  next.anchors.push_back({"A4", Vec3(10, 10, 3.0), 0.0});
  Engine fresh(next, options);
  fresh.CarryOver(old_engine);
  const std::vector<AnchorBiasEstimate> kept = fresh.Calibration();
  ASSERT_EQ(kept.size(), 5u);
  EXPECT_EQ(kept[0].samples, 60);
  EXPECT_NEAR(kept[3].bias, kBias[3], 1e-9);
  EXPECT_EQ(kept[2].samples, 0);
  EXPECT_EQ(kept[4].samples, 0);
}

// What a restart restores (core::Engine::SaveCalibration / RestoreCalibration): every figure and
// the history, only to an anchor of the same id, position and bias; nonsense is refused whole.
TEST(OnlineCalibration, EngineSavesAndRestoresItsStateOnlyForTheSameAnchors) {
  Site site;
  site.name = "square";
  site.bounds_max = Vec2(20, 20);
  const double xy[4][2] = {{0, 0}, {20, 0}, {20, 20}, {0, 20}};
  for (int j = 0; j < 4; ++j) {
    site.anchors.push_back({"A" + std::to_string(j), Vec3(xy[j][0], xy[j][1], 3.0), 0.0});
  }
  site.tags.push_back({"ref", TagKind::kReference, 1.0, Vec3(6, 7, 1.0)});
  site.radio.range_sigma = 0.05;
  EngineOptions options;
  options.calibration.apply = true;
  options.calibration.history_interval_s = 1.0;
  Engine engine(site, options);
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0.0, 0.03);
  for (int k = 0; k < 120; ++k) {
    RangeEpoch e;
    e.tag = "ref";
    e.t = 1000.0 + 0.5 * k;
    for (int j = 0; j < 4; ++j) {
      const double bias = 0.1 * j;
      e.ranges.push_back({site.anchors[static_cast<std::size_t>(j)].id,
                          (Vec3(6, 7, 1) - site.anchors[static_cast<std::size_t>(j)].pos).norm() +
                              bias + noise(rng)});
    }
    EngineOutput out;
    ASSERT_TRUE(engine.Push(e, e.t, &out).ok());
  }
  const std::vector<SavedAnchorCalibration> saved = engine.SaveCalibration();
  ASSERT_EQ(saved.size(), 4u);
  EXPECT_EQ(saved[2].anchor, "A2");
  EXPECT_EQ(saved[2].x, 20.0);
  EXPECT_GE(saved[2].state.history.size(), 50u);

  // The same site: everything back, to the bit.
  Engine again(site, options);
  EXPECT_EQ(again.RestoreCalibration(saved), 4);
  const auto before = engine.Calibration(), after = again.Calibration();
  for (std::size_t j = 0; j < 4; ++j) {
    EXPECT_EQ(after[j].bias, before[j].bias);
    EXPECT_EQ(after[j].sigma, before[j].sigma);
    EXPECT_EQ(after[j].samples, before[j].samples);
    EXPECT_TRUE(after[j].applied);
    ASSERT_EQ(after[j].history.size(), before[j].history.size());
    EXPECT_EQ(after[j].history.back().t, before[j].history.back().t);
    EXPECT_EQ(again.online_calibration().Correction(static_cast<int>(j)),
              engine.online_calibration().Correction(static_cast<int>(j)));
  }
  EXPECT_NEAR(after[3].bias, 0.3, 0.02);

  // A2 moved by 1 cm and A3's site bias changed: those two start again.
  Site moved = site;
  moved.anchors[2].pos.x() += 0.01;
  moved.anchors[3].bias = 0.05;
  Engine elsewhere(moved, options);
  EXPECT_EQ(elsewhere.RestoreCalibration(saved), 2);
  EXPECT_EQ(elsewhere.Calibration()[2].samples, 0);
  EXPECT_EQ(elsewhere.Calibration()[3].samples, 0);
  EXPECT_EQ(elsewhere.Calibration()[1].samples, before[1].samples);

  // A state no calibration makes (NaN, a negative count, history out of order) is refused.
  OnlineCalibration cal(1, options.calibration);
  AnchorCalibrationState bad = saved[0].state;
  bad.mean = std::nan("");
  EXPECT_FALSE(cal.Restore(0, bad));
  bad = saved[0].state;
  bad.samples = -1;
  EXPECT_FALSE(cal.Restore(0, bad));
  bad = saved[0].state;
  std::swap(bad.history.front(), bad.history.back());
  EXPECT_FALSE(cal.Restore(0, bad));
  EXPECT_EQ(cal.Estimate(0).samples, 0);
  EXPECT_FALSE(cal.Restore(1, saved[0].state));  // no anchor 1
}

}  // namespace
}  // namespace rtls::core
