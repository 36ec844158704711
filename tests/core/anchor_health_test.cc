// Anchor health on a seeded simulation through the real Engine: a 30 x 20 m hall with 10 anchors,
// 6 AGVs at 2 Hz and 2 reference tags at 1 Hz, 10 minutes. One anchor dies, one's bias drifts by
// 30 cm over the 10 minutes, one is blocked (NLOS: +0.8-1.5 m on every range).
#include "core/anchor_health.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "core/engine.h"

namespace rtls::core {
namespace {

Site Hall() {
  Site s;
  s.name = "hall";
  s.bounds_max = Vec2(30, 20);
  const double xy[10][2] = {{0, 0},   {10, 0},  {20, 0},  {30, 0}, {0, 20},
                            {10, 20}, {20, 20}, {30, 20}, {0, 10}, {30, 10}};
  for (int i = 0; i < 10; ++i) {
    s.anchors.push_back(
        {"A" + std::to_string(i), Vec3(xy[i][0], xy[i][1], 3.0 + 0.3 * (i % 3)), 0.0});
  }
  for (int k = 0; k < 6; ++k)
    s.tags.push_back({"agv-" + std::to_string(k), TagKind::kAgv, 1.0, std::nullopt});
  s.tags.push_back({"ref-0", TagKind::kReference, 1.0, Vec3(8, 6, 1.0)});
  s.tags.push_back({"ref-1", TagKind::kReference, 1.0, Vec3(22, 14, 1.0)});
  s.radio.range_sigma = 0.05;
  return s;
}

constexpr int kDead = 3;  // silent from kDeadAt on
constexpr double kDeadAt = 120.0;
constexpr int kDrift = 5;    // bias 0 -> 0.30 m linearly over 600 s
constexpr int kBlocked = 7;  // NLOS from kBlockedAt on
constexpr double kBlockedAt = 240.0;

struct SimRun {
  std::map<std::string, std::vector<AnchorHealthEvent>> events;  // by anchor
  double drift_true_at = 0.0;            // when the drift passed the bias threshold
  std::vector<AnchorHealthReport> last;  // the last evaluation's
};

// What else the simulation does: the engine's calibration.apply (health then judges calibrated
// ranges), and a constant bias on anchor kDrift instead of every fault.
struct Extra {
  bool calibrate = false;
  double constant_bias = 0.0;  // m on every range of anchor kDrift, faults off (when not 0)
};

// `faults` false: every anchor healthy.
SimRun Simulate(bool faults, std::uint64_t seed, AnchorHealthOptions options = {},
                bool references = true, Extra extra = {}) {
  const Site site = Hall();
  EngineOptions engine_options;
  engine_options.calibration.apply = extra.calibrate;
  Engine engine(site, engine_options);
  AnchorHealth health(site, options);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.05);
  std::uniform_real_distribution<double> nlos(0.8, 1.5);
  const double t0 = 1765600000.0;
  SimRun run;
  run.drift_true_at = options.bias_threshold / 0.30 * 600.0;
  const auto ranges = [&](const std::string& tag, const Vec3& p, double t) {
    RangeEpoch e;
    e.tag = tag;
    e.t = t0 + t;
    for (int j = 0; j < 10; ++j) {
      if (faults && j == kDead && t >= kDeadAt) continue;
      const Anchor& a = site.anchors[static_cast<std::size_t>(j)];
      double d = (p - a.pos).norm() + noise(rng);
      if (faults && j == kDrift) d += 0.30 * t / 600.0;
      if (faults && j == kBlocked && t >= kBlockedAt) d += nlos(rng);
      if (j == kDrift) d += extra.constant_bias;
      e.ranges.push_back({a.id, d, {}, {}});
    }
    EngineOutput out;
    const Measurement m = e;
    EXPECT_TRUE(engine.Push(m, t0 + t, &out).ok());
    health.Observe(m, out.fixes.data(), out.fixes.size(), t0 + t,
                   extra.calibrate ? &engine.online_calibration() : nullptr);
  };
  for (int step = 0; step < 1200; ++step) {  // 0.5 s steps, 600 s
    const double t = 0.5 * step;
    for (int k = 0; k < 6; ++k) {
      const double w = 0.03 + 0.004 * k, ph = 1.1 * k;
      const Vec3 p(15.0 + 12.0 * std::sin(w * t + ph),
                   10.0 + 7.0 * std::sin(1.3 * w * t + 2.0 * ph), 1.0);
      ranges("agv-" + std::to_string(k), p, t + 0.01 * k);
    }
    if (references && step % 2 == 0) {
      ranges("ref-0", Vec3(8, 6, 1.0), t + 0.1);
      ranges("ref-1", Vec3(22, 14, 1.0), t + 0.2);
    }
    std::vector<AnchorHealthEvent> events;
    run.last = health.Evaluate(t0 + t + 0.3, &events);  // the server evaluates about every second
    for (auto& e : events) {
      e.t -= t0;
      run.events[e.anchor].push_back(e);
    }
  }
  return run;
}

// The first time `anchor` turned `state`, or -1.
double FirstFlag(const SimRun& run, int anchor, AnchorState state) {
  const auto it = run.events.find("A" + std::to_string(anchor));
  if (it == run.events.end()) return -1.0;
  for (const auto& e : it->second) {
    if (e.state == state) return e.t;
  }
  return -1.0;
}

TEST(AnchorHealth, DeadDriftingAndBlockedAnchorsAreFlaggedWithinThirtySecondsAndNoHealthyOne) {
  const SimRun run = Simulate(true, 42);
  for (const auto& [anchor, events] : run.events) {
    for (const auto& e : events) {
      std::printf("%6.1f s  %s -> %s: %s\n", e.t, anchor.c_str(), AnchorStateName(e.state),
                  e.reason.c_str());
    }
  }
  const double dead = FirstFlag(run, kDead, AnchorState::kSilent);
  const double drift = FirstFlag(run, kDrift, AnchorState::kSuspect);
  const double blocked = FirstFlag(run, kBlocked, AnchorState::kSuspect);
  // Dead at 120 s; the bias passes bias_threshold 0.15 m at 300 s; blocked at 240 s.
  EXPECT_GT(dead, kDeadAt);
  EXPECT_LE(dead, kDeadAt + 30.0);
  EXPECT_GT(drift, run.drift_true_at - 60.0);  // not long before it is true (0.12 m)
  EXPECT_LE(drift, run.drift_true_at + 30.0);
  EXPECT_GT(blocked, kBlockedAt);
  EXPECT_LE(blocked, kBlockedAt + 30.0);
  for (const auto& [anchor, events] : run.events) {
    if (anchor == "A3" || anchor == "A5" || anchor == "A7") continue;
    ADD_FAILURE() << anchor << " (healthy) was flagged " << AnchorStateName(events.front().state)
                  << " at " << events.front().t << " s: " << events.front().reason;
  }
}

TEST(AnchorHealth, WithoutReferenceTagsTheRejectionsFlagTheBlockedAnchor) {
  const SimRun run = Simulate(true, 7, {}, false);
  for (const auto& [anchor, events] : run.events) {
    for (const auto& e : events) {
      std::printf("%6.1f s  %s -> %s: %s\n", e.t, anchor.c_str(), AnchorStateName(e.state),
                  e.reason.c_str());
    }
  }
  const double dead = FirstFlag(run, kDead, AnchorState::kSilent);
  const double blocked = FirstFlag(run, kBlocked, AnchorState::kSuspect);
  EXPECT_GT(dead, kDeadAt);
  EXPECT_LE(dead, kDeadAt + 30.0);
  EXPECT_GT(blocked, kBlockedAt);
  EXPECT_LE(blocked, kBlockedAt + 30.0);
  for (const auto& [anchor, events] : run.events) {
    if (anchor == "A3" || anchor == "A5" || anchor == "A7") continue;
    ADD_FAILURE() << anchor << " (healthy) was flagged at " << events.front().t
                  << " s: " << events.front().reason;
  }
}

TEST(AnchorHealth, NoHealthyAnchorIsFlaggedInTenMinutesOverSeeds) {
  for (std::uint64_t seed : {1u, 2u, 3u}) {
    const SimRun run = Simulate(false, seed);
    const SimRun no_refs = Simulate(false, seed + 10, {}, false);
    for (const auto& [anchor, events] : no_refs.events) {
      ADD_FAILURE() << "seed " << seed + 10 << " (no references): " << anchor << " flagged at "
                    << events.front().t << " s: " << events.front().reason;
    }
    for (const auto& [anchor, events] : run.events) {
      ADD_FAILURE() << "seed " << seed << ": " << anchor << " flagged "
                    << AnchorStateName(events.front().state) << " at " << events.front().t
                    << " s: " << events.front().reason;
    }
  }
}

void PrintEvents(const SimRun& run) {
  for (const auto& [anchor, events] : run.events) {
    for (const auto& e : events) {
      std::printf("%6.1f s  %s -> %s: %s\n", e.t, anchor.c_str(), AnchorStateName(e.state),
                  e.reason.c_str());
    }
  }
}

// With calibration.apply the engine takes a constant bias out of every tag's ranges once it has
// learnt it from the reference tags: health judges the calibrated ranges, so the anchor is not
// suspect once learnt (it is, while the raw ranges are judged: the contrast below).
TEST(AnchorHealth, WithCalibrationAppliedAConstantBiasOnceLearntIsNotSuspect) {
  Extra extra;
  extra.constant_bias = 0.30;
  extra.calibrate = true;
  const SimRun run = Simulate(false, 21, {}, true, extra);
  PrintEvents(run);
  const std::string biased = "A" + std::to_string(kDrift);
  // Flagged at most while it was being learnt (50 reference ranges: 25 s at 2 a second, then the
  // window's raw samples age out): ok from 90 s on, to the end.
  const auto it = run.events.find(biased);
  if (it != run.events.end()) {
    EXPECT_EQ(it->second.back().state, AnchorState::kOk) << it->second.back().reason;
    EXPECT_LT(it->second.back().t, 90.0);
  }
  const AnchorHealthReport& r = run.last[static_cast<std::size_t>(kDrift)];
  EXPECT_EQ(r.state, AnchorState::kOk) << r.reason;
  EXPECT_TRUE(r.calibrated);
  EXPECT_NEAR(r.bias_raw, 0.30, 0.03);  // what the reference tags see raw
  EXPECT_LT(std::abs(r.bias), 0.03);    // and after the learnt bias
  EXPECT_LT(std::abs(r.residual_mean), 0.05);
  EXPECT_LT(std::abs(r.bias_drift), 0.05);
  for (const auto& [anchor, events] : run.events) {
    if (anchor == biased) continue;
    ADD_FAILURE() << anchor << " (healthy) was flagged at " << events.front().t
                  << " s: " << events.front().reason;
  }
  // The same anchor judged on its raw ranges (no calibration): suspect to the end.
  extra.calibrate = false;
  const SimRun raw = Simulate(false, 21, {}, true, extra);
  const AnchorHealthReport& r_raw = raw.last[static_cast<std::size_t>(kDrift)];
  EXPECT_EQ(r_raw.state, AnchorState::kSuspect);
  EXPECT_FALSE(r_raw.calibrated);
  EXPECT_NEAR(r_raw.bias, 0.30, 0.03);
}

// With calibration.apply, a bias that drifts (0 -> 30 cm over 10 min) is still flagged: the
// calibration follows it only with a lag of rate x time constant (0.15 m, never beyond the
// threshold), but the raw bias moves by more than bias_threshold within the drift window. The dead
// and the blocked anchor are flagged as without calibration (the blocked one's NLOS is gated).
TEST(AnchorHealth, WithCalibrationAppliedADriftingBiasIsStillFlagged) {
  Extra extra;
  extra.calibrate = true;
  const SimRun run = Simulate(true, 42, {}, true, extra);
  PrintEvents(run);
  const double dead = FirstFlag(run, kDead, AnchorState::kSilent);
  const double drift = FirstFlag(run, kDrift, AnchorState::kSuspect);
  const double blocked = FirstFlag(run, kBlocked, AnchorState::kSuspect);
  EXPECT_GT(dead, kDeadAt);
  EXPECT_LE(dead, kDeadAt + 30.0);
  EXPECT_GT(drift, run.drift_true_at - 60.0);
  EXPECT_LE(drift, run.drift_true_at + 30.0);
  EXPECT_GT(blocked, kBlockedAt);
  EXPECT_LE(blocked, kBlockedAt + 30.0);
  const AnchorHealthReport& r = run.last[static_cast<std::size_t>(kDrift)];
  EXPECT_TRUE(r.calibrated);
  EXPECT_EQ(r.state, AnchorState::kSuspect) << r.reason;
  EXPECT_GT(r.bias_drift, 0.15);
  for (const auto& [anchor, events] : run.events) {
    if (anchor == "A3" || anchor == "A5" || anchor == "A7") continue;
    ADD_FAILURE() << anchor << " (healthy) was flagged at " << events.front().t
                  << " s: " << events.front().reason;
  }
}

TEST(AnchorHealth, AnAnchorNeverHeardTurnsSilentAfterTheSettingAndBackWhenHeard) {
  const Site site = Hall();
  AnchorHealthOptions options;
  options.silent_after_s = 5.0;
  AnchorHealth health(site, options);
  std::vector<AnchorHealthEvent> events;
  for (int j = 1; j < 10; ++j) health.Heard(j, 100.0);
  health.Evaluate(104.0, &events);
  EXPECT_TRUE(events.empty());
  for (int j = 1; j < 10; ++j) health.Heard(j, 105.5);
  const auto reports = health.Evaluate(105.5, &events);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].anchor, "A0");
  EXPECT_EQ(events[0].state, AnchorState::kSilent);
  EXPECT_EQ(reports[0].last_heard, -1.0);
  EXPECT_EQ(reports[1].last_heard, 105.5);
  events.clear();
  health.Heard(0, 106.0);
  health.Evaluate(106.0, &events);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_EQ(events[0].state, AnchorState::kOk);
}

TEST(AnchorHealth, ReportsRatesSharesAndBiasOverTheWindow) {
  const Site site = Hall();
  AnchorHealthOptions options;
  options.window_s = 10.0;
  AnchorHealth health(site, options);
  // Anchor 2: heard 4 times a second for 10 s, in 40 fixes of which 10 rejected, residual +0.02
  // in the 30 it was used, reference bias -0.05 in 20 samples.
  for (int i = 0; i < 40; ++i) {
    const double t = 200.0 + 0.25 * i;
    health.Heard(2, t);
    const double res = 0.02;
    health.InFix(2, i % 4 == 0, i % 4 == 0 ? nullptr : &res, t);
    if (i % 2 == 0) health.ReferenceBias(2, -0.05, t);
  }
  const auto r = health.Evaluate(209.9, nullptr)[2];
  // 40 heard over the 9.9 s since the first report (the window is not full yet).
  EXPECT_NEAR(r.reports_per_s, 40.0 / 9.9, 1e-9);
  EXPECT_EQ(r.fixes, 40);
  EXPECT_DOUBLE_EQ(r.rejected_share, 0.25);
  EXPECT_NEAR(r.residual_mean, 0.02, 1e-12);
  EXPECT_NEAR(r.bias, -0.05, 1e-12);
  EXPECT_EQ(r.bias_samples, 20);
  EXPECT_EQ(r.state, AnchorState::kOk);  // 25 % < 30 %, |bias| 5 cm < 15 cm
  // 30 s later the window holds nothing of it: silent, and the figures are empty.
  const auto later = health.Evaluate(240.0, nullptr)[2];
  EXPECT_EQ(later.state, AnchorState::kSilent);
  EXPECT_EQ(later.fixes, 0);
  EXPECT_EQ(later.bias_samples, 0);
}

TEST(AnchorHealth, OptionsNameTheBadSetting) {
  AnchorHealthOptions o;
  std::string why;
  EXPECT_TRUE(o.Valid(&why));
  o.suspect_rejected_share = 1.5;
  EXPECT_FALSE(o.Valid(&why));
  EXPECT_NE(why.find("suspect_rejected_share"), std::string::npos);
  o = {};
  o.drift_window_s = 5.0;
  EXPECT_FALSE(o.Valid(&why));
  EXPECT_NE(why.find("drift_window_s"), std::string::npos);
}

}  // namespace
}  // namespace rtls::core
