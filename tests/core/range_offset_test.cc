// The tag's common range offset (core/range_offset.h): learned from epoch fits where the geometry
// separates it from the position, left alone where it does not, and the Engine's track with it
// consistent (NEES) on a simulated tag whose ranges all carry one offset.
#include "core/range_offset.h"

#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "core/engine.h"
#include "core/toa_solver.h"

namespace rtls::core {
namespace {

constexpr double kSigma = 0.05;

std::vector<Vec3> Hall() {
  return {{0, 0, 3.0}, {10, 0, 3.4}, {20, 0, 3.1}, {20, 14, 2.9}, {10, 14, 3.3}, {0, 14, 3.2}};
}

Vec3 Walk(double t) {
  return Vec3(10.0 + 7.0 * std::sin(0.11 * t), 7.0 + 5.0 * std::sin(0.17 * t + 0.4), 1.2);
}

std::vector<RangeObservation> Epoch(const std::vector<Vec3>& anchors, const Vec3& p, double offset,
                                    std::mt19937_64& rng) {
  std::normal_distribution<double> noise(0.0, kSigma);
  std::vector<RangeObservation> obs;
  for (const Vec3& a : anchors) {
    RangeObservation o;
    o.anchor = a;
    o.range = (p - a).norm() + offset + noise(rng);
    o.sigma = kSigma;
    obs.push_back(o);
  }
  return obs;
}

// Epochs solved in 2D at the tag's height after the learned offset is taken off; returns the fixes'
// RMSE over the last half.
double Learn(const std::vector<Vec3>& anchors, double offset, int epochs, RangeOffset* learned,
             std::uint64_t seed, std::vector<Vec3> (*path)(int) = nullptr) {
  std::mt19937_64 rng(seed);
  double sum_sq = 0.0;
  int n = 0;
  for (int k = 0; k < epochs; ++k) {
    const Vec3 p = path ? path(k)[0] : Walk(0.1 * k);
    std::vector<RangeObservation> obs = Epoch(anchors, p, offset, rng);
    for (RangeObservation& o : obs) o.range -= learned->value();
    const Solution s = SolveToa2D(obs.data(), static_cast<int>(obs.size()), p.z(), SolverOptions());
    if (!s.ok()) continue;
    learned->ObserveFit(obs.data(), static_cast<int>(obs.size()), s.rejected, s.pos, 2);
    if (k >= epochs / 2) {
      sum_sq += (s.pos - p).head<2>().squaredNorm();
      ++n;
    }
  }
  return std::sqrt(sum_sq / std::max(n, 1));
}

TEST(RangeOffset, LearnsACommonOffsetFromEpochFitsInsideTheAnchors) {
  RangeOffset learned, off;
  const double with = Learn(Hall(), 0.20, 600, &learned, 3);
  RangeOffsetOptions none;
  none.min_observability = 2.0;  // never observable: the plain solve
  RangeOffset plain(none);
  const double without = Learn(Hall(), 0.20, 600, &plain, 3);
  std::printf("offset 0.20 m: learned %.4f m from %d fits; 2D RMSE %.4f m (without %.4f m)\n",
              learned.value(), learned.samples(), with, without);
  EXPECT_NEAR(learned.value(), 0.20, 0.01);
  EXPECT_EQ(plain.samples(), 0);
  EXPECT_LT(with, without);
  // Unbiased ranges: it stays at about zero (the fits' noise only).
  const double clean = Learn(Hall(), 0.0, 600, &off, 4);
  std::printf("offset 0: learned %.4f m; 2D RMSE %.4f m\n", off.value(), clean);
  EXPECT_NEAR(off.value(), 0.0, 0.01);
}

TEST(RangeOffset, LeavesItAloneWhereTheGeometryCannotSeparateItFromThePosition) {
  // Four anchors in a 2 m cluster, the tag 30-40 m out: a common offset only moves the fix
  // radially, so no epoch teaches it.
  const std::vector<Vec3> cluster = {{0, 0, 1.0}, {2, 0, 1.2}, {2, 1.8, 1.1}, {0, 1.8, 1.3}};
  RangeOffset learned;
  Learn(cluster, 0.2, 300, &learned, 5,
        [](int k) { return std::vector<Vec3>{Vec3(30.0 + 0.03 * k, 25.0, 1.2)}; });
  EXPECT_EQ(learned.samples(), 0);
  EXPECT_EQ(learned.value(), 0.0);
}

TEST(RangeOffset, RejectedRangesAndDegenerateInputTeachNothing) {
  RangeOffset learned;
  learned.ObserveFit(nullptr, 0, 0, Vec3::Zero(), 2);
  std::mt19937_64 rng(6);
  const Vec3 p(8, 6, 1.2);
  std::vector<RangeObservation> obs = Epoch(Hall(), p, 0.0, rng);
  learned.ObserveFit(obs.data(), static_cast<int>(obs.size()), 0, p, 4);  // no such dimension
  // Every range but three rejected: no redundancy left for the offset in 2D.
  learned.ObserveFit(obs.data(), static_cast<int>(obs.size()), 0b000111u, p, 2);
  EXPECT_EQ(learned.samples(), 0);
  // One range far off that the fit rejected does not count.
  obs[2].range += 3.0;
  learned.ObserveFit(obs.data(), static_cast<int>(obs.size()), 0b000100u, p, 2);
  EXPECT_EQ(learned.samples(), 1);
  EXPECT_LT(std::abs(learned.value()), 0.1);
}

// The Engine's tracked fixes on a tag whose ranges all carry +0.15 m: with the offset learned the
// track's NEES (2D position) stays near its 2 degrees of freedom; without it, the offset the
// model does not know shows up as error and NEES.
struct TrackRun {
  double rmse = 0.0;
  double nees = 0.0;
};

TrackRun Track(double offset, bool learn, std::uint64_t seed) {
  Site site;
  site.name = "sim";
  site.bounds_min = Vec2(-5, -5);
  site.bounds_max = Vec2(25, 19);
  site.radio.range_sigma = kSigma;
  const std::vector<Vec3> anchors = Hall();
  for (size_t i = 0; i < anchors.size(); ++i) {
    site.anchors.push_back(Anchor{"A" + std::to_string(i), anchors[i], 0.0});
  }
  site.tags.push_back(TagInfo{"t", TagKind::kPerson, 1.2, std::nullopt});
  EngineOptions eo;
  eo.range_offset = learn;
  Engine engine(site, eo);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, kSigma);
  double sum_sq = 0.0, sum_nees = 0.0;
  int n = 0;
  for (int k = 0; k < 1200; ++k) {
    const double s = 0.1 * k;
    const Vec3 p = Walk(s);
    RangeEpoch e;
    e.tag = "t";
    e.t = 100.0 + s;
    for (size_t a = 0; a < anchors.size(); ++a) {
      e.ranges.push_back(Range{site.anchors[a].id, (p - anchors[a]).norm() + offset + noise(rng),
                               std::nullopt, std::nullopt});
    }
    EngineOutput out;
    EXPECT_TRUE(engine.Push(e, e.t, &out).ok());
    if (k < 600) continue;  // the second minute: the offset (memory 400 epochs) has settled
    for (const Fix& f : out.fixes) {
      const Vec2 err = (f.pos - p).head<2>();
      const Eigen::Matrix2d cov = f.cov.topLeftCorner<2, 2>();
      sum_sq += err.squaredNorm();
      sum_nees += err.dot(cov.ldlt().solve(err));
      ++n;
    }
  }
  return {std::sqrt(sum_sq / std::max(n, 1)), sum_nees / std::max(n, 1)};
}

TEST(RangeOffset, TheEngineTrackStaysConsistentWithTheOffsetLearned) {
  const TrackRun on = Track(0.15, true, 7);
  const TrackRun off = Track(0.15, false, 7);
  const TrackRun clean = Track(0.0, true, 7);
  std::printf(
      "offset +0.15 m: learned RMSE %.4f m, NEES %.2f; not learned RMSE %.4f m, NEES %.2f; "
      "no offset, learned: RMSE %.4f m, NEES %.2f (2 expected)\n",
      on.rmse, on.nees, off.rmse, off.nees, clean.rmse, clean.nees);
  EXPECT_LT(on.rmse, off.rmse);
  // Not overconfident: the mean NEES of 600 fixes within chi-square(2)'s 99 % band for its
  // (time-correlated) samples, with and without an offset to learn.
  EXPECT_LT(on.nees, 2.0 * 1.3);
  EXPECT_LT(clean.nees, 2.0 * 1.3);
  EXPECT_GT(off.nees, on.nees);
}

}  // namespace
}  // namespace rtls::core
