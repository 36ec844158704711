#include "core/smoother.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <random>
#include <vector>

namespace rtls::core {
namespace {

// A CWNA truth (the tracker's own model, accel sigma 0.5 m/s^2) sampled at 10 Hz with 0.1 m fixes.
struct Simulated {
  std::vector<TrackPoint> points;
  std::vector<Vec2> truth;
};

Simulated SimulateTrack(int steps, std::uint64_t seed, double start_t = 0.0) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> gauss(0.0, 1.0);
  constexpr double kDt = 0.1;
  const Tracker::Covariance f = Tracker::Transition(kDt);
  const Tracker::Covariance q_chol =
      Eigen::LLT<Tracker::Covariance>(Tracker::ProcessNoise(kDt, 0.5)).matrixL();
  Tracker::State x;
  x << 5.0, 5.0, 0.8, 0.3;
  Simulated sim;
  for (int k = 0; k < steps; ++k) {
    if (k > 0) {
      Tracker::State w;
      for (int i = 0; i < 4; ++i) w(i) = gauss(rng);
      x = f * x + q_chol * w;
    }
    TrackPoint p;
    p.t = start_t + kDt * k;
    p.pos = Vec3(x(0) + 0.1 * gauss(rng), x(1) + 0.1 * gauss(rng), 1.0);
    p.cov = Mat3::Identity() * 0.01;
    sim.points.push_back(p);
    sim.truth.push_back(x.head<2>());
  }
  return sim;
}

SmootherOptions Options() {
  SmootherOptions o;
  o.tracker.accel_sigma = 0.5;
  // The random-walk velocity of a 60 s CWNA truth drifts past any vehicle's speed (sigma 0.5 *
  // sqrt(60) ~ 3.9 m/s): the speed check would rightly cut it.
  o.tracker.max_speed = 1e3;
  return o;
}

TEST(Smoother, SmoothedRmseIsBelowTheFilteredRmseOnASimulatedTrack) {
  const Simulated sim = SimulateTrack(600, 99);
  const std::vector<SmoothedPoint> out = SmoothTrack(sim.points, Options());
  ASSERT_EQ(out.size(), sim.points.size());
  double filtered2 = 0.0, smoothed2 = 0.0, raw2 = 0.0;
  int inside = 0;
  for (size_t i = 0; i < out.size(); ++i) {
    const Vec2 es = out[i].pos.head<2>() - sim.truth[i];
    filtered2 += (out[i].filtered.head<2>() - sim.truth[i]).squaredNorm();
    smoothed2 += es.squaredNorm();
    raw2 += (sim.points[i].pos.head<2>() - sim.truth[i]).squaredNorm();
    // Consistency of the smoothed covariance: the 2D error inside its 95 % ellipse
    // (chi-square(2) 0.95 = 5.99) about 95 % of the time.
    const Mat2 c = out[i].cov.topLeftCorner<2, 2>();
    if (es.dot(c.ldlt().solve(es)) <= 5.99) ++inside;
  }
  const double n = static_cast<double>(out.size());
  const double raw = std::sqrt(raw2 / n), filtered = std::sqrt(filtered2 / n),
               smoothed = std::sqrt(smoothed2 / n);
  std::printf("RMSE raw %.4f m, filtered %.4f m, smoothed %.4f m; %.1f %% in the 95 %% ellipse\n",
              raw, filtered, smoothed, 100.0 * inside / n);
  // For this model the steady-state filter sigma per axis is ~6 cm and the smoother's ~4 cm
  // (the two-sided estimate uses the future fixes too; this seed: 0.085 against 0.051 m 2D RMSE):
  // expect at least a 15 % reduction.
  EXPECT_LT(smoothed, 0.85 * filtered);
  EXPECT_LT(filtered, raw);
  EXPECT_GT(inside / n, 0.9);
  EXPECT_LT(inside / n, 0.99);
}

TEST(Smoother, TheLastPointEqualsTheForwardFilter) {
  // RTS starts from the filtered estimate at the end: nothing later can change it.
  const Simulated sim = SimulateTrack(50, 3);
  const std::vector<SmoothedPoint> out = SmoothTrack(sim.points, Options());
  EXPECT_LT((out.back().pos - out.back().filtered).norm(), 1e-12);
}

TEST(Smoother, AGapSplitsTheTrackIntoSegmentsSmoothedSeparately) {
  // Two 10 s stretches 5 s apart (max_gap is 2 s): two segments, the second restarting at its first
  // fix; the first segment's smoothed positions must not depend on the second's fixes.
  Simulated a = SimulateTrack(100, 1, 0.0);
  const Simulated b = SimulateTrack(100, 2, 15.0);
  const std::vector<SmoothedPoint> alone = SmoothTrack(a.points, Options());
  a.points.insert(a.points.end(), b.points.begin(), b.points.end());
  const std::vector<SmoothedPoint> both = SmoothTrack(a.points, Options());
  ASSERT_EQ(both.size(), 200u);
  EXPECT_EQ(both[99].segment, 0);
  EXPECT_EQ(both[100].segment, 1);
  for (size_t i = 0; i < 100; ++i) EXPECT_LT((both[i].pos - alone[i].pos).norm(), 1e-12) << i;
}

TEST(Smoother, AnOutlierIsMarkedUnusedAndDoesNotBendTheTrack) {
  Simulated sim = SimulateTrack(200, 5);
  const std::vector<SmoothedPoint> clean = SmoothTrack(sim.points, Options());
  sim.points[100].pos.x() += 5.0;  // a 5 m NLOS jump
  const std::vector<SmoothedPoint> out = SmoothTrack(sim.points, Options());
  EXPECT_FALSE(out[100].used);
  EXPECT_TRUE(out[100].valid);
  EXPECT_TRUE(out[99].used);
  // The gated fix left the filter as if it had not been there: the same smoothed track except that
  // step 100 lost its fix, so step 100 moves by at most about one sigma.
  EXPECT_LT((out[100].pos - clean[100].pos).norm(), 0.1);
  EXPECT_LT((out[150].pos - clean[150].pos).norm(), 0.02);
}

TEST(Smoother, AnEmptyTrackGivesAnEmptyResult) { EXPECT_TRUE(SmoothTrack({}, Options()).empty()); }

TEST(Smoother, SmoothsIn3DWhenAsked) {
  Simulated sim = SimulateTrack(100, 8);
  for (auto& p : sim.points) p.cov = Mat3::Identity() * 0.01;
  SmootherOptions o = Options();
  o.three_d = true;
  const std::vector<SmoothedPoint> out = SmoothTrack(sim.points, o);
  ASSERT_EQ(out.size(), 100u);
  // The z fixes are exactly 1.0 with 0.1 m claimed sigma: the smoothed z stays at 1.
  for (const auto& p : out) EXPECT_NEAR(p.pos.z(), 1.0, 1e-6);
  EXPECT_GT(out[50].cov(2, 2), 0.0);
}

}  // namespace
}  // namespace rtls::core
