#include "core/tracker.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <random>
#include <vector>

namespace rtls::core {
namespace {

// Wilson-Hilferty: the p-quantile of chi-square(k) from the normal quantile z_p; within 0.1 % for
// k >= 100, which the run-averaged bounds below use (k = dof * runs).
double ChiSquareQuantile(double k, double z) {
  const double a = 2.0 / (9.0 * k);
  return k * std::pow(1.0 - a + z * std::sqrt(a), 3.0);
}

// A constant-velocity truth driven by the model's own white acceleration (exact CWNA samples),
// observed by fixes with covariance r. Seeded.
struct Simulation {
  std::vector<double> t;
  std::vector<Tracker::State> truth;
  std::vector<Vec3> fixes;
};

Simulation Simulate(std::mt19937_64* rng, int steps, double dt, double accel_sigma, const Mat2& r,
                    double init_velocity_sigma) {
  std::normal_distribution<double> gauss(0.0, 1.0);
  const Tracker::Covariance f = Tracker::Transition(dt);
  const Tracker::Covariance q_chol =
      Eigen::LLT<Tracker::Covariance>(Tracker::ProcessNoise(dt, accel_sigma)).matrixL();
  const Mat2 r_chol = Eigen::LLT<Mat2>(r).matrixL();
  Simulation sim;
  Tracker::State x;
  x << 10.0, 5.0, init_velocity_sigma * gauss(*rng), init_velocity_sigma * gauss(*rng);
  for (int k = 0; k < steps; ++k) {
    if (k > 0) {
      Tracker::State w;
      for (int i = 0; i < 4; ++i) w(i) = gauss(*rng);
      x = f * x + q_chol * w;
    }
    const Vec2 n(gauss(*rng), gauss(*rng));
    const Vec2 z = x.head<2>() + r_chol * n;
    sim.t.push_back(1000.0 + k * dt);
    sim.truth.push_back(x);
    sim.fixes.emplace_back(z.x(), z.y(), 1.0);
  }
  return sim;
}

Mat3 Cov3(const Mat2& r) {
  Mat3 c = Mat3::Zero();
  c.topLeftCorner<2, 2>() = r;
  c(2, 2) = 1e-4;
  return c;
}

TEST(Tracker, ProcessNoiseIsTheIntegralOfWhiteAcceleration) {
  // q = 2^2 = 4, dt = 0.5: Q_pp = q dt^3/3 = 4 * 0.125 / 3 = 1/6, Q_pv = q dt^2/2 = 0.5,
  // Q_vv = q dt = 2; the axes are independent.
  const Tracker::Covariance q = Tracker::ProcessNoise(0.5, 2.0);
  EXPECT_NEAR(q(0, 0), 1.0 / 6.0, 1e-12);
  EXPECT_NEAR(q(0, 2), 0.5, 1e-12);
  EXPECT_NEAR(q(2, 0), 0.5, 1e-12);
  EXPECT_NEAR(q(2, 2), 2.0, 1e-12);
  EXPECT_NEAR(q(1, 1), 1.0 / 6.0, 1e-12);
  EXPECT_EQ(q(0, 1), 0.0);
  EXPECT_EQ(q(0, 3), 0.0);
}

TEST(Tracker, AverageNeesAndNisLieWithinTheirChiSquareBounds) {
  constexpr int kRuns = 50;
  constexpr int kSteps = 100;
  constexpr double kDt = 0.1;
  constexpr double kAccel = 0.5;
  Mat2 r;
  r << 0.010, 0.003, 0.003, 0.020;
  TrackerOptions options;
  options.accel_sigma = kAccel;
  options.init_velocity_sigma = 1.0;
  // Gates and checks off: the test measures the filter's own consistency, not its truncation.
  options.fix_gate = 1e12;
  options.max_speed = 1e6;
  options.max_position_sigma = 1e6;

  std::mt19937_64 rng(20261213);
  std::vector<double> nees_sum(kSteps, 0.0), nis_sum(kSteps, 0.0);
  double nees_all = 0.0, nis_all = 0.0;
  for (int run = 0; run < kRuns; ++run) {
    const Simulation sim = Simulate(&rng, kSteps, kDt, kAccel, r, options.init_velocity_sigma);
    Tracker tracker(options);
    for (int k = 0; k < kSteps; ++k) {
      const TrackUpdate u = tracker.UpdateFix(sim.t[k], sim.fixes[k], Cov3(r));
      ASSERT_TRUE(Applied(u)) << TrackUpdateName(u);
      const Tracker::State e = sim.truth[k] - tracker.state();
      const double nees = e.dot(tracker.covariance().ldlt().solve(e));
      nees_sum[k] += nees;
      if (k > 0) {
        nis_sum[k] += tracker.last_nis();
        nis_all += tracker.last_nis();
      }
      nees_all += nees;
    }
  }
  // Per step, the run average of NEES (4 dof) is chi-square(4 * 50) / 50: its 95 % two-sided bounds
  // are chi2_0.025(200)/50 = 3.25 and chi2_0.975(200)/50 = 4.83 (z = -/+1.96). NIS (2 dof):
  // chi2(100)/50 in [1.48, 2.59]. About 95 % of the steps should fall inside; 88 % leaves room for
  // the chance of a test run (the steps are correlated).
  const double nees_lo = ChiSquareQuantile(4.0 * kRuns, -1.96) / kRuns;
  const double nees_hi = ChiSquareQuantile(4.0 * kRuns, 1.96) / kRuns;
  const double nis_lo = ChiSquareQuantile(2.0 * kRuns, -1.96) / kRuns;
  const double nis_hi = ChiSquareQuantile(2.0 * kRuns, 1.96) / kRuns;
  int nees_in = 0, nis_in = 0;
  for (int k = 0; k < kSteps; ++k) {
    const double nees = nees_sum[k] / kRuns;
    if (nees >= nees_lo && nees <= nees_hi) ++nees_in;
    if (k > 0) {
      const double nis = nis_sum[k] / kRuns;
      if (nis >= nis_lo && nis <= nis_hi) ++nis_in;
    }
  }
  const double nees_mean = nees_all / (kRuns * kSteps);
  const double nis_mean = nis_all / (kRuns * (kSteps - 1));
  std::printf(
      "NEES mean %.3f (4 dof), %d/%d steps in [%.2f, %.2f]; NIS mean %.3f (2 dof), %d/%d in "
      "[%.2f, %.2f]\n",
      nees_mean, nees_in, kSteps, nees_lo, nees_hi, nis_mean, nis_in, kSteps - 1, nis_lo, nis_hi);
  EXPECT_GE(nees_in, 88);
  EXPECT_GE(nis_in, 87);
  // The grand means over 5000 correlated samples: within 10 % of the dof.
  EXPECT_NEAR(nees_mean, 4.0, 0.4);
  EXPECT_NEAR(nis_mean, 2.0, 0.2);
}

// A tag standing still at (3, 4), fixes of 5 cm sigma at 10 Hz.
Tracker SettledTracker(const TrackerOptions& options, double* t) {
  Tracker tracker(options);
  const Mat3 cov = Cov3(Mat2::Identity() * 0.0025);
  std::mt19937_64 rng(7);
  std::normal_distribution<double> gauss(0.0, 0.05);
  for (int k = 0; k < 50; ++k) {
    *t = 100.0 + 0.1 * k;
    tracker.UpdateFix(*t, Vec3(3.0 + gauss(rng), 4.0 + gauss(rng), 1.0), cov);
  }
  return tracker;
}

TEST(Tracker, AFixFiveMetresAwayIsGatedAndTheTrackDoesNotJump) {
  double t = 0.0;
  Tracker tracker = SettledTracker({}, &t);
  const Vec3 before = tracker.position();
  // Position sigma about 2 cm after 5 s of 5 cm fixes: NIS of a 5 m jump ~ 25 / (0.0025 + 0.0004)
  // ~ 8600, far above the 13.8 gate.
  const TrackUpdate u =
      tracker.UpdateFix(t + 0.1, Vec3(8.0, 4.0, 1.0), Cov3(Mat2::Identity() * 0.0025));
  EXPECT_EQ(u, TrackUpdate::kGated);
  EXPECT_GT(tracker.last_nis(), 1000.0);
  EXPECT_LT((tracker.position() - before).norm(), 0.05);
  EXPECT_TRUE(tracker.valid());
}

TEST(Tracker, ConsecutiveRefusedFixesRestartTheTrackWhereTheTagNowIs) {
  TrackerOptions options;
  options.max_consecutive_rejected = 5;
  double t = 0.0;
  Tracker tracker = SettledTracker(options, &t);
  const Mat3 cov = Cov3(Mat2::Identity() * 0.0025);
  // The tag was carried 10 m away: four refusals, and the fifth fix restarts the track there.
  for (int k = 1; k <= 4; ++k) {
    const TrackUpdate u = tracker.UpdateFix(t + 0.1 * k, Vec3(13.0, 4.0, 1.0), cov);
    EXPECT_FALSE(Applied(u)) << k;
  }
  EXPECT_EQ(tracker.UpdateFix(t + 0.5, Vec3(13.0, 4.0, 1.0), cov), TrackUpdate::kInitialized);
  EXPECT_NEAR(tracker.position().x(), 13.0, 1e-9);
  EXPECT_EQ(tracker.restarts(), 1);
}

TEST(Tracker, TheTrackIsLostAfterAGapAndRestartsFromTheNextFix) {
  TrackerOptions options;
  options.max_gap = 2.0;
  double t = 0.0;
  Tracker tracker = SettledTracker(options, &t);
  tracker.Predict(t + 1.9);
  EXPECT_TRUE(tracker.valid());  // 1.9 s <= max_gap
  tracker.Predict(t + 2.5);
  EXPECT_FALSE(tracker.valid());
  // A range cannot restart it; a fix does, at the fix (even 6 m away: no speed check across a gap).
  EXPECT_EQ(tracker.UpdateRange(t + 2.6, Vec3(0, 0, 3), 5.0, 0.05), TrackUpdate::kNotInitialized);
  EXPECT_EQ(tracker.UpdateFix(t + 3.0, Vec3(9.0, 4.0, 1.0), Cov3(Mat2::Identity() * 0.0025)),
            TrackUpdate::kInitialized);
  EXPECT_TRUE(tracker.valid());
  EXPECT_NEAR(tracker.position().x(), 9.0, 1e-9);
  EXPECT_EQ(tracker.velocity().norm(), 0.0);
}

TEST(Tracker, AFixThatNeedsMoreThanTheMaximumSpeedIsRefused) {
  TrackerOptions options;
  options.accel_sigma = 2.0;  // a loose model, so that the NIS gate alone would let the jump in
  options.max_speed = 2.0;
  double t = 0.0;
  Tracker slow = SettledTracker(options, &t);
  TrackerOptions fast_options = options;
  fast_options.max_speed = 100.0;
  double t2 = 0.0;
  Tracker fast = SettledTracker(fast_options, &t2);
  // 1.5 s coast: position variance grows by about q dt^3/3 = 4 * 3.375 / 3 = 4.5 m^2, so a 5 m jump
  // has NIS ~ 25 / 4.5 ~ 5.6 < 13.8 and passes the gate. But from the last update's position (sigma
  // ~2 cm) and the fix's 5 cm, it needs (5 - 3 * 0.054) / 1.5 = 3.2 m/s > 2 m/s.
  const Mat3 cov = Cov3(Mat2::Identity() * 0.0025);
  EXPECT_EQ(slow.UpdateFix(t + 1.5, Vec3(8.0, 4.0, 1.0), cov), TrackUpdate::kImplausibleSpeed);
  EXPECT_EQ(fast.UpdateFix(t2 + 1.5, Vec3(8.0, 4.0, 1.0), cov), TrackUpdate::kAccepted);
  EXPECT_LT(fast.last_nis(), 13.82);
}

TEST(Tracker, RangesFromTwoAnchorsKeepAMovingTrackAlive) {
  // Anchors at (0, 0, 3) and (20, 0, 3); the tag drives along y = 8 at 0.5 m/s, 1 m high. Two
  // circles meet in two points (y = +8 and its mirror y = -8); the track's prior picks the right
  // one.
  TrackerOptions options;
  options.accel_sigma = 0.3;
  options.height = 1.0;
  Tracker tracker(options);
  const Vec3 anchors[2] = {Vec3(0, 0, 3), Vec3(20, 0, 3)};
  std::mt19937_64 rng(11);
  std::normal_distribution<double> gauss(0.0, 1.0);
  auto truth = [](double t) { return Vec3(2.0 + 0.5 * t, 8.0, 1.0); };
  // 2 s of fixes (0.1 m) to start, then 30 s of ranges (3 cm) alternating between the two anchors.
  for (int k = 0; k <= 20; ++k) {
    const double t = 0.1 * k;
    const Vec3 p = truth(t) + Vec3(0.1 * gauss(rng), 0.1 * gauss(rng), 0.0);
    tracker.UpdateFix(t, p, Cov3(Mat2::Identity() * 0.01));
  }
  int accepted = 0;
  double max_error = 0.0;
  for (int k = 1; k <= 600; ++k) {
    const double t = 2.0 + 0.05 * k;
    const Vec3& a = anchors[k % 2];
    const double d = (truth(t) - a).norm() + 0.03 * gauss(rng);
    if (tracker.UpdateRange(t, a, d, 0.03) == TrackUpdate::kAccepted) ++accepted;
    if (t > 5.0) max_error = std::max(max_error, (tracker.position() - truth(t)).head<2>().norm());
  }
  EXPECT_TRUE(tracker.valid());
  EXPECT_GE(accepted, 590);  // at 99.9 % gates about 1 in 1000 is refused
  // Along y the two ranges give dy ~ sigma / sin(angle between the rays) ~ a few cm; after 30 s the
  // track is still within 0.2 m of the truth (x = 17 m at the end).
  EXPECT_LT(max_error, 0.2);
  EXPECT_NEAR(tracker.velocity().x(), 0.5, 0.1);
}

TEST(Tracker, TheRangeJacobianMatchesANumericOne) {
  // Central differences (step 1e-6 m) of h(x) = |p - a| against the analytic row, 2D and 3D.
  const Vec3 anchor(1.0, -2.0, 3.0);
  Tracker::State x2;
  x2 << 4.0, 5.0, 0.3, -0.2;
  double h = 0.0;
  Eigen::Matrix<double, 1, 4> j2;
  ASSERT_TRUE(Tracker::RangeModel(x2, anchor, 1.0, &h, &j2));
  // |(3, 7, -2)| = sqrt(9 + 49 + 4) = sqrt(62).
  EXPECT_NEAR(h, std::sqrt(62.0), 1e-12);
  for (int i = 0; i < 4; ++i) {
    Tracker::State lo = x2, hi = x2;
    lo(i) -= 1e-6;
    hi(i) += 1e-6;
    double hlo = 0.0, hhi = 0.0;
    Eigen::Matrix<double, 1, 4> unused;
    Tracker::RangeModel(lo, anchor, 1.0, &hlo, &unused);
    Tracker::RangeModel(hi, anchor, 1.0, &hhi, &unused);
    EXPECT_NEAR(j2(i), (hhi - hlo) / 2e-6, 1e-8) << i;
  }
  Tracker3D::State x3;
  x3 << 4.0, 5.0, 0.5, 0.3, -0.2, 0.1;
  Eigen::Matrix<double, 1, 6> j3;
  ASSERT_TRUE(Tracker3D::RangeModel(x3, anchor, 0.0, &h, &j3));
  for (int i = 0; i < 6; ++i) {
    Tracker3D::State lo = x3, hi = x3;
    lo(i) -= 1e-6;
    hi(i) += 1e-6;
    double hlo = 0.0, hhi = 0.0;
    Eigen::Matrix<double, 1, 6> unused;
    Tracker3D::RangeModel(lo, anchor, 0.0, &hlo, &unused);
    Tracker3D::RangeModel(hi, anchor, 0.0, &hhi, &unused);
    EXPECT_NEAR(j3(i), (hhi - hlo) / 2e-6, 1e-8) << i;
  }
  EXPECT_FALSE(Tracker::RangeModel(x2, Vec3(4.0, 5.0, 1.0), 1.0, &h, &j2));
}

TEST(Tracker, RangeUpdatesHaveAConsistentNis) {
  // 4 anchors at the corners of 20 m x 12 m, 3 m high; a CWNA truth (0.5 m/s^2) at 1 m; one range
  // of 5 cm every 25 ms, round robin. 20 runs of 400 ranges after a 10-fix start. The mean NIS of
  // 8000 1-dof updates is 1 with a standard error of sqrt(2 / 8000) = 0.016 (if independent):
  // within 0.1 of 1 leaves room for the EKF's linearisation and the correlation.
  const Vec3 anchors[4] = {Vec3(0, 0, 3), Vec3(20, 0, 3), Vec3(20, 12, 3), Vec3(0, 12, 3)};
  TrackerOptions options;
  options.accel_sigma = 0.5;
  options.range_gate = 1e12;
  options.max_speed = 1e6;
  std::mt19937_64 rng(77);
  std::normal_distribution<double> gauss(0.0, 1.0);
  double nis_sum = 0.0;
  int n = 0;
  for (int run = 0; run < 20; ++run) {
    Mat2 r = Mat2::Identity() * 0.01;
    // Fixes of 0.1 m every 25 ms for 10 steps start the track, then ranges only.
    const Simulation sim = Simulate(&rng, 410, 0.025, options.accel_sigma, r, 0.5);
    Tracker tracker(options);
    for (int k = 0; k < 410; ++k) {
      if (k < 10) {
        tracker.UpdateFix(sim.t[k], sim.fixes[k], Cov3(r));
        continue;
      }
      const Vec3& a = anchors[k % 4];
      const Vec3 p(sim.truth[k](0), sim.truth[k](1), 1.0);
      const double d = (p - a).norm() + 0.05 * gauss(rng);
      ASSERT_EQ(tracker.UpdateRange(sim.t[k], a, d, 0.05), TrackUpdate::kAccepted);
      nis_sum += tracker.last_nis();
      ++n;
    }
  }
  const double mean = nis_sum / n;
  std::printf("range NIS mean %.3f over %d updates (1 dof)\n", mean, n);
  EXPECT_NEAR(mean, 1.0, 0.1);
}

TEST(Tracker, ARangeBeforeAnyFixIsIgnored) {
  Tracker tracker;
  EXPECT_EQ(tracker.UpdateRange(1.0, Vec3(0, 0, 3), 5.0, 0.05), TrackUpdate::kNotInitialized);
  EXPECT_FALSE(tracker.initialized());
}

TEST(Tracker, BadInputIsRefusedWithoutChangingTheTrack) {
  double t = 0.0;
  Tracker tracker = SettledTracker({}, &t);
  const Tracker::State before = tracker.state();
  const double nan = std::nan("");
  EXPECT_EQ(tracker.UpdateFix(t + 0.1, Vec3(nan, 0, 1), Mat3::Identity()), TrackUpdate::kInvalid);
  EXPECT_EQ(tracker.UpdateFix(t + 0.1, Vec3(3, 4, 1), Mat3::Zero()), TrackUpdate::kInvalid);
  EXPECT_EQ(tracker.UpdateRange(t + 0.1, Vec3(0, 0, 3), 5.0, 0.0), TrackUpdate::kInvalid);
  EXPECT_EQ(tracker.UpdateFix(t - 1.0, Vec3(3, 4, 1), Mat3::Identity() * 0.01),
            TrackUpdate::kOutOfOrder);
  EXPECT_EQ(tracker.state(), before);
}

TEST(Tracker, PositionAtExtrapolatesWithoutChangingTheTrack) {
  Tracker tracker;
  tracker.UpdateFix(0.0, Vec3(0, 0, 1), Mat3::Identity() * 0.01);
  tracker.UpdateFix(1.0, Vec3(1, 0, 1), Mat3::Identity() * 0.01);
  const Tracker::State s = tracker.state();
  const Vec3 ahead = tracker.PositionAt(2.0);
  // x(2) = x(1) + vx * 1.
  EXPECT_NEAR(ahead.x(), s(0) + s(2), 1e-12);
  EXPECT_EQ(tracker.state(), s);
  EXPECT_EQ(tracker.time(), 1.0);
}

// The turn test's truth: 1 m/s along +x for 5 s, then a 90-degree turn in 0.5 s to 1 m/s along +y.
Vec2 TurnTruth(double t) {
  if (t <= 5.0) return Vec2(t, 0.0);
  const double radius = 0.5 / (M_PI / 2.0);  // 0.5 s of arc at 1 m/s
  if (t <= 5.5) {
    const double a = (t - 5.0) / radius;
    return Vec2(5.0 + radius * std::sin(a), radius * (1.0 - std::cos(a)));
  }
  return Vec2(5.0 + radius, radius + (t - 5.5));
}

// RMSE over the 3 s after the turn (or, straight, over 1-5 s, before it).
double TurnRmse(bool adaptive, bool straight) {
  TrackerOptions options;
  options.accel_sigma = 0.1;  // tuned for straight driving
  options.adaptive = adaptive;
  Tracker tracker(options);
  std::mt19937_64 rng(3);
  std::normal_distribution<double> gauss(0.0, 0.05);
  const Mat3 cov = Cov3(Mat2::Identity() * 0.0025);
  double sum = 0.0;
  int n = 0;
  for (int k = 0; k <= 100; ++k) {
    const double t = 0.1 * k;
    const Vec2 p = TurnTruth(t);
    tracker.UpdateFix(t, Vec3(p.x() + gauss(rng), p.y() + gauss(rng), 1.0), cov);
    if (straight ? (t > 1.0 && t <= 5.0) : (t > 5.0 && t <= 8.0)) {
      sum += (tracker.position().head<2>() - p).squaredNorm();
      ++n;
    }
  }
  return std::sqrt(sum / n);
}

TEST(Tracker, AdaptiveNoiseFollowsATurnBetterThanAFixedLowNoise) {
  const double fixed = TurnRmse(false, false);
  const double adaptive = TurnRmse(true, false);
  const double fixed_straight = TurnRmse(false, true);
  const double adaptive_straight = TurnRmse(true, true);
  std::printf(
      "turn RMSE over the 3 s after it: fixed q %.3f m, adaptive %.3f m; straight: %.3f, %.3f\n",
      fixed, adaptive, fixed_straight, adaptive_straight);
  // Over 50 seeds (a tuning run of these defaults) the means were 0.170 m fixed against 0.074 m
  // adaptive after the turn, and 0.034 against 0.035 m on the straight: the manoeuvre detector
  // costs little where nothing happens.
  EXPECT_LT(adaptive, 0.7 * fixed);
  EXPECT_LT(adaptive_straight, 1.25 * fixed_straight);
}

TEST(Tracker3D, FollowsAClimbingTrack) {
  TrackerOptions options;
  Tracker3D tracker(options);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> gauss(0.0, 0.05);
  Vec3 p;
  for (int k = 0; k <= 100; ++k) {
    const double t = 0.1 * k;
    p = Vec3(0.5 * t, 0.2 * t, 1.0 + 0.1 * t);
    tracker.UpdateFix(t, p + Vec3(gauss(rng), gauss(rng), gauss(rng)), Mat3::Identity() * 0.0025);
  }
  // Within 3 sigma of the tracker's own covariance (position ~2-3 cm, velocity ~0.1 m/s per axis).
  const Tracker3D::Covariance& c = tracker.covariance();
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(tracker.position()(i), p(i), 3.0 * std::sqrt(c(i, i))) << i;
  }
  EXPECT_NEAR(tracker.velocity().z(), 0.1, 3.0 * std::sqrt(c(5, 5)));
}

}  // namespace
}  // namespace rtls::core
