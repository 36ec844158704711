// K-means baseline (second paper, section 2.1) on clustered fixes.
#include "core/kmeans.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

namespace rtls::core {
namespace {

// Three of the paper's static points (table 1, m), fixes scattered with sigma 0.1 m per axis.
const Vec2 kTargets[] = {{5.36, 3.10}, {10.05, 2.59}, {13.76, 6.82}};

std::vector<Vec2> Scatter(int per_target, double sigma, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma);
  std::vector<Vec2> pts;
  for (int k = 0; k < per_target; ++k) {
    for (const Vec2& t : kTargets) pts.emplace_back(t.x() + noise(rng), t.y() + noise(rng));
  }
  return pts;
}

TEST(KMeans, ClusterCentresLandOnTheStaticTargets) {
  const auto pts = Scatter(500, 0.1, 11);
  const KMeansResult r = KMeans(pts, 3);
  ASSERT_TRUE(r.ok);
  EXPECT_TRUE(r.converged);
  // Each centre is a mean of 500 fixes: standard error 0.1 / sqrt(500) = 4.5 mm per axis; allow 2
  // cm.
  for (const Vec2& t : kTargets) {
    double best = 1e9;
    for (const Vec2& c : r.centres) best = std::min(best, (c - t).norm());
    EXPECT_LT(best, 0.02);
  }
  for (int s : r.sizes) EXPECT_EQ(s, 500);
  // Points were pushed in target order: every point of a target shares that target's cluster.
  for (std::size_t i = 3; i < pts.size(); ++i) EXPECT_EQ(r.assignment[i], r.assignment[i % 3]);
  // Inertia: 1500 points x 2 axes x sigma^2 = 30 m^2, within the sampling error.
  EXPECT_NEAR(r.inertia, 30.0, 3.0);
}

TEST(KMeans, TheSameSeedGivesTheSameAnswer) {
  const auto pts = Scatter(100, 0.5, 3);
  KMeansOptions o;
  o.seed = 99;
  const KMeansResult a = KMeans(pts, 4, o);
  const KMeansResult b = KMeans(pts, 4, o);
  ASSERT_TRUE(a.ok);
  EXPECT_EQ(a.assignment, b.assignment);
  for (int c = 0; c < 4; ++c) EXPECT_EQ(a.centres[c], b.centres[c]);
}

TEST(KMeans, OneClusterIsTheMean) {
  const std::vector<Vec2> pts = {{0, 0}, {2, 0}, {2, 2}, {0, 2}};
  const KMeansResult r = KMeans(pts, 1);
  ASSERT_TRUE(r.ok);
  // The mean of the square's corners is its centre (1, 1); inertia 4 x 2 = 8.
  EXPECT_NEAR((r.centres[0] - Vec2(1, 1)).norm(), 0.0, 1e-12);
  EXPECT_NEAR(r.inertia, 8.0, 1e-12);
}

TEST(KMeans, AsManyClustersAsPointsPutsACentreOnEachPoint) {
  const std::vector<Vec2> pts = {{0, 0}, {5, 0}, {0, 5}};
  const KMeansResult r = KMeans(pts, 3);
  ASSERT_TRUE(r.ok);
  EXPECT_NEAR(r.inertia, 0.0, 1e-12);
}

TEST(KMeans, BadInputIsRefused) {
  EXPECT_FALSE(KMeans({}, 1).ok);
  EXPECT_FALSE(KMeans({{0, 0}}, 2).ok);
  EXPECT_FALSE(KMeans({{0, 0}}, 0).ok);
  EXPECT_FALSE(KMeans({{0, std::nan("")}, {1, 1}}, 1).ok);
}

}  // namespace
}  // namespace rtls::core
