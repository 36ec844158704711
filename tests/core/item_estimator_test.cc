// The item estimator: the dwell estimate against the batch Cramer-Rao bound of the links it keeps,
// NLOS links dropped (rack geometry, hints, biased residuals), moves flagged and placed again,
// an estimate from the first fix, bounded memory, shelf levels. Ranges simulated here, seeded.
#include "core/item_estimator.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>
#include <random>
#include <vector>

#include "core/toa_solver.h"

namespace rtls::core {
namespace {

constexpr double kSigma = 0.05;
constexpr double kHeight = 1.0;

std::vector<Vec3> HallAnchors() {
  return {{0, 0, 6},  {20, 0, 6},  {20, 14, 6}, {0, 14, 6},
          {10, 0, 6}, {10, 14, 6}, {0, 7, 6},   {20, 7, 6}};
}

// One epoch of ranges to `anchors` from p; bias[i] is added to range i (NLOS), hint[i] hinted.
std::vector<RangeObservation> Epoch(const Vec3& p, const std::vector<Vec3>& anchors,
                                    std::mt19937_64* rng, const std::vector<double>& bias = {},
                                    const std::vector<bool>& hint = {}) {
  std::normal_distribution<double> noise(0.0, kSigma);
  std::vector<RangeObservation> obs;
  for (size_t i = 0; i < anchors.size(); ++i) {
    RangeObservation o;
    o.anchor = anchors[i];
    o.range = (p - anchors[i]).norm() + noise(*rng) + (i < bias.size() ? bias[i] : 0.0);
    o.sigma = kSigma;
    o.nlos_hint = i < hint.size() && hint[i];
    obs.push_back(o);
  }
  return obs;
}

Solution Fix(const std::vector<RangeObservation>& obs, double height = kHeight) {
  SolverOptions so;
  so.rejection = OutlierRejection::kAuto;
  return SolveToa2D(obs.data(), static_cast<int>(obs.size()), height, so);
}

ItemEstimatorOptions Declared() {
  ItemEstimatorOptions o;
  o.height = kHeight;
  o.range_sigma = kSigma;
  return o;
}

// (sum_i n / sigma^2 j_i j_i^T)^-1 over x, y at the truth: the batch bound of n epochs.
Mat2 Crb2(const Vec3& p, const std::vector<Vec3>& anchors, int n) {
  Mat2 info = Mat2::Zero();
  for (const Vec3& a : anchors) {
    const Vec2 j = (p - a).head<2>() / (p - a).norm();
    info += n / (kSigma * kSigma) * j * j.transpose();
  }
  return info.inverse();
}

TEST(ItemEstimator, HasASettlingEstimateFromTheFirstFixOn) {
  std::mt19937_64 rng(1);
  ItemEstimator item(Declared(), nullptr, nullptr);
  EXPECT_FALSE(item.Estimate().has_value());
  const auto obs = Epoch(Vec3(5, 5, kHeight), HallAnchors(), &rng);
  item.Push(0.0, Fix(obs), obs.data(), static_cast<int>(obs.size()));
  const auto est = item.Estimate();
  ASSERT_TRUE(est.has_value());
  EXPECT_EQ(est->state, "settling");
  EXPECT_GT(est->sigma, 0.0);
  EXPECT_LT((est->pos - Vec3(5, 5, kHeight)).head<2>().norm(), 0.2);
}

TEST(ItemEstimator, IgnoresAFixThatIsNotOk) {
  ItemEstimator item(Declared(), nullptr, nullptr);
  Solution bad;
  bad.status = SolveStatus::kTooFewAnchors;
  EXPECT_EQ(item.Push(0.0, bad, nullptr, 0), ItemEstimator::State::kSettling);
  EXPECT_FALSE(item.Estimate().has_value());
}

TEST(ItemEstimator, LongDwellIsWithinOnePointTwoTimesTheBatchBoundOfItsLinks) {
  // 40 seeds x 600 epochs of 8 Gaussian ranges: RMSE over the seeds against sqrt(trace CRB) of
  // the 600 epochs (the bound of the whole dwell, not of a sample of it). The RMSE of 40 draws is
  // known to ~11 %, so 1.2x has margin for an efficient estimator.
  const Vec3 truth(13.5, 4.2, kHeight);
  const int seeds = 40, epochs = 600;
  double sq = 0.0;
  for (int s = 0; s < seeds; ++s) {
    std::mt19937_64 rng(100 + static_cast<std::uint64_t>(s));
    ItemEstimator item(Declared(), nullptr, nullptr);
    for (int k = 0; k < epochs; ++k) {
      const auto obs = Epoch(truth, HallAnchors(), &rng);
      item.Push(0.1 * k, Fix(obs), obs.data(), static_cast<int>(obs.size()));
    }
    ASSERT_EQ(item.state(), ItemEstimator::State::kAtRest);
    EXPECT_EQ(item.moves(), 0);
    EXPECT_EQ(item.kept_links(), 8);
    sq += (item.Estimate()->pos - truth).head<2>().squaredNorm();
  }
  const double rmse = std::sqrt(sq / seeds);
  const double bound = std::sqrt(Crb2(truth, HallAnchors(), epochs).trace());
  std::printf("item at rest, %d epochs: RMSE %.2f mm, CRB %.2f mm, ratio %.3f\n", epochs,
              rmse * 1e3, bound * 1e3, rmse / bound);
  EXPECT_LT(rmse, 1.2 * bound);
}

TEST(ItemEstimator, DropsALinkWhoseMeanStaysBiased) {
  // Anchor 2's range is 0.4 m long at every epoch (a steady reflection no geometry knows of): the
  // residual test drops it, and the estimate is near the bound of the other seven.
  const Vec3 truth(6.0, 9.0, kHeight);
  std::mt19937_64 rng(5);
  ItemEstimator item(Declared(), nullptr, nullptr);
  const std::vector<double> bias{0, 0, 0.4, 0, 0, 0, 0, 0};
  for (int k = 0; k < 300; ++k) {
    const auto obs = Epoch(truth, HallAnchors(), &rng, bias);
    item.Push(0.1 * k, Fix(obs), obs.data(), static_cast<int>(obs.size()));
  }
  EXPECT_EQ(item.kept_links(), 7);
  EXPECT_EQ(item.moves(), 0);
  // The bound of 7 links x 300 epochs is ~2 mm: 1 cm is 5 of it.
  EXPECT_LT((item.Estimate()->pos - truth).head<2>().norm(), 0.01);
}

TEST(ItemEstimator, DropsLinksTheNlosHintFlagsMostOfTheTime) {
  const Vec3 truth(14.0, 10.0, kHeight);
  std::mt19937_64 rng(6);
  std::bernoulli_distribution often(0.8);
  std::exponential_distribution<double> udp(1.0 / 0.4);
  ItemEstimator item(Declared(), nullptr, nullptr);
  for (int k = 0; k < 300; ++k) {
    // Anchors 0 and 5: the direct path lost most of the time (hinted), a reflection's excess.
    const bool h0 = often(rng), h5 = often(rng);
    const std::vector<double> bias{h0 ? udp(rng) : 0.0, 0, 0, 0, 0, h5 ? udp(rng) : 0.0, 0, 0};
    const auto obs = Epoch(truth, HallAnchors(), &rng, bias, {h0, false, false, false, false, h5});
    item.Push(0.1 * k, Fix(obs), obs.data(), static_cast<int>(obs.size()));
  }
  EXPECT_EQ(item.kept_links(), 6);
  EXPECT_LT((item.Estimate()->pos - truth).head<2>().norm(), 0.01);
}

TEST(ItemEstimator, DropsLinksThroughARackTheSiteGeometryKnows) {
  // A 5.5 m rack 1 m west of the item hides the three west anchors (x = 0); their ranges 0.3 m
  // long. The other five anchors are in line of sight.
  Site site;
  site.anchors.clear();
  Shelf rack;
  rack.id = "R1";
  rack.polygon = {{4, -1}, {5, -1}, {5, 9}, {4, 9}};
  rack.height = 5.5;
  site.shelves.push_back(rack);
  const LosIndex los(site);
  const Vec3 truth(6.0, 4.0, kHeight);
  std::vector<double> bias;
  for (const Vec3& a : HallAnchors()) bias.push_back(los.Blocked(a, truth) ? 0.3 : 0.0);
  int blocked = 0;
  for (double b : bias) blocked += b > 0.0 ? 1 : 0;
  ASSERT_EQ(blocked, 3);
  std::mt19937_64 rng(7);
  ItemEstimator item(Declared(), &site, &los);
  for (int k = 0; k < 200; ++k) {
    const auto obs = Epoch(truth, HallAnchors(), &rng, bias);
    item.Push(0.1 * k, Fix(obs), obs.data(), static_cast<int>(obs.size()));
  }
  EXPECT_EQ(item.kept_links(), 5);
  EXPECT_LT((item.Estimate()->pos - truth).head<2>().norm(), 0.01);
  EXPECT_EQ(item.Estimate()->shelf, "R1");
}

TEST(ItemEstimator, KeepsALinkThroughARackWhoseRangesStayAsTightAsTheRadios) {
  // The same rack hides the three west anchors, but its goods only delay their direct path by
  // ~1 cm (no reflection): their ranges are as tight as line of sight, so after tight_min_n ranges
  // they count as clean (the residual test would drop them if their delay showed) and all eight
  // links are kept.
  Site site;
  site.anchors.clear();
  Shelf rack;
  rack.id = "R1";
  rack.polygon = {{4, -1}, {5, -1}, {5, 9}, {4, 9}};
  rack.height = 5.5;
  site.shelves.push_back(rack);
  const LosIndex los(site);
  const Vec3 truth(6.0, 4.0, kHeight);
  std::vector<double> bias;
  for (const Vec3& a : HallAnchors()) bias.push_back(los.Blocked(a, truth) ? 0.01 : 0.0);
  std::mt19937_64 rng(7);
  ItemEstimator item(Declared(), &site, &los);
  for (int k = 0; k < 200; ++k) {
    const auto obs = Epoch(truth, HallAnchors(), &rng, bias);
    item.Push(0.1 * k, Fix(obs), obs.data(), static_cast<int>(obs.size()));
  }
  EXPECT_EQ(item.kept_links(), 8);
  // 200 epochs of 8 links: the bound is ~1.6 mm a coordinate; the 1 cm delays move it by less.
  EXPECT_LT((item.Estimate()->pos - truth).head<2>().norm(), 0.01);
  // The same links with a reflection's spread (an exponential excess of 0.3 m mean) stay out.
  std::exponential_distribution<double> udp(1.0 / 0.3);
  ItemEstimator spread(Declared(), &site, &los);
  for (int k = 0; k < 200; ++k) {
    std::vector<double> excess;
    for (double b : bias) excess.push_back(b > 0.0 ? udp(rng) : 0.0);
    const auto obs = Epoch(truth, HallAnchors(), &rng, excess);
    spread.Push(0.1 * k, Fix(obs), obs.data(), static_cast<int>(obs.size()));
  }
  EXPECT_EQ(spread.kept_links(), 5);
  EXPECT_LT((spread.Estimate()->pos - truth).head<2>().norm(), 0.01);
}

TEST(ItemEstimator, FlagsAMoveWithinTwoSecondsAndPlacesTheItemAgainWithinFiveOfStopping) {
  // 30 s at A, carried at up to 1.2 m/s (1 m/s^2) to B 6 m away, 30 s at B; 2 Hz, with a steady
  // 0.3 m NLOS excess on one link at A and on another at B (biased but steady links still testify).
  const Vec3 a(4.0, 4.0, kHeight), b(10.0, 4.0, kHeight);
  std::mt19937_64 rng(3);
  ItemEstimator item(Declared(), nullptr, nullptr);
  const double dt = 0.5;
  double t = 0.0;
  auto push = [&](const Vec3& p, const std::vector<double>& bias) {
    const auto obs = Epoch(p, HallAnchors(), &rng, bias);
    item.Push(t, Fix(obs), obs.data(), static_cast<int>(obs.size()));
    t += dt;
  };
  for (int k = 0; k < 60; ++k) push(a, {0, 0.3});
  ASSERT_EQ(item.state(), ItemEstimator::State::kAtRest);
  EXPECT_LT((item.Estimate()->pos - a).norm(), 0.02);
  const double start = t;
  double flagged = -1.0;
  // Carry: accelerate at 1 m/s^2 to 1.2 m/s, cruise, brake: 6 m take ~6.2 s.
  double x = 0.0, v = 0.0;
  while (x < 6.0) {
    const double brake = std::sqrt(2.0 * 1.0 * (6.0 - x));
    v = std::min({v + dt, 1.2, brake});
    x = std::min(6.0, x + std::max(v, 0.05) * dt);
    push(a + (b - a) * (x / 6.0), {});
    if (flagged < 0.0 && item.state() == ItemEstimator::State::kMoving) flagged = t - dt;
  }
  const double stopped = t - dt;
  ASSERT_GE(flagged, 0.0);
  EXPECT_LE(flagged - start, 2.0);
  double placed = -1.0;
  for (int k = 0; k < 60; ++k) {
    push(b, {0, 0, 0, 0.3});
    if (placed < 0.0 && item.state() != ItemEstimator::State::kMoving &&
        (item.Estimate()->pos - b).head<2>().norm() < 0.1) {
      placed = t - dt;
    }
  }
  ASSERT_GE(placed, 0.0);
  EXPECT_LE(placed - stopped, 5.0);
  EXPECT_EQ(item.moves(), 1);
  EXPECT_EQ(item.state(), ItemEstimator::State::kAtRest);
  EXPECT_LT((item.Estimate()->pos - b).head<2>().norm(), 0.02);
  EXPECT_GE(item.Estimate()->since, stopped - 1.0);
}

TEST(ItemEstimator, StandingStillNeverFlagsAMoveUnderUdpSpikes) {
  // 20 minutes at 2 Hz with one link losing its direct path 20 % of the time (0.4 m mean excess):
  // the clipped CUSUM does not alarm.
  const Vec3 truth(9.0, 6.0, kHeight);
  std::mt19937_64 rng(11);
  std::bernoulli_distribution lost(0.2);
  std::exponential_distribution<double> udp(1.0 / 0.4);
  ItemEstimator item(Declared(), nullptr, nullptr);
  for (int k = 0; k < 2400; ++k) {
    const std::vector<double> bias{0, 0, 0, lost(rng) ? udp(rng) : 0.0};
    const auto obs = Epoch(truth, HallAnchors(), &rng, bias);
    item.Push(0.5 * k, Fix(obs), obs.data(), static_cast<int>(obs.size()));
  }
  EXPECT_EQ(item.moves(), 0);
  EXPECT_LT((item.Estimate()->pos - truth).head<2>().norm(), 0.01);
}

TEST(ItemEstimator, SolvesTheHeightWithoutADeclaredOne) {
  // Anchors at 6 m (and two at 4 m on the walls), an item at 2.7 m, no declared height: the dwell
  // solves z to a few cm, so that its level is right.
  std::vector<Vec3> anchors = HallAnchors();
  anchors.push_back({0, 3, 4});
  anchors.push_back({20, 11, 4});
  const Vec3 truth(8.0, 5.0, 2.7);
  std::mt19937_64 rng(13);
  ItemEstimatorOptions o;
  o.range_sigma = kSigma;
  o.start_height = 1.0;
  ItemEstimator item(o, nullptr, nullptr);
  for (int k = 0; k < 200; ++k) {
    const auto obs = Epoch(truth, anchors, &rng);
    item.Push(0.5 * k, Fix(obs, 1.0), obs.data(), static_cast<int>(obs.size()));
  }
  EXPECT_EQ(item.moves(), 0);
  EXPECT_NEAR(item.Estimate()->pos.z(), 2.7, 0.05);
  EXPECT_LT((item.Estimate()->pos - truth).head<2>().norm(), 0.02);
}

TEST(ItemEstimator, KeepsAtMostMaxLinksLinks) {
  // 40 anchors heard 4 at a time in a cycle of 10 epochs: the estimator remembers at most
  // max_links (memory is bounded); with every link forgotten before it is heard again it has only
  // its first fix to go on, which it keeps.
  std::vector<Vec3> ring;
  for (int i = 0; i < 40; ++i) {
    const double a = 2.0 * M_PI * i / 40;
    ring.push_back({10 + 10 * std::cos(a), 7 + 7 * std::sin(a), 6});
  }
  ItemEstimatorOptions o = Declared();
  o.max_links = 12;
  ItemEstimator item(o, nullptr, nullptr);
  std::mt19937_64 rng(17);
  for (int k = 0; k < 400; ++k) {
    std::vector<Vec3> some;
    for (int j = 0; j < 4; ++j) some.push_back(ring[static_cast<size_t>((k * 4 + j * 10) % 40)]);
    const auto obs = Epoch(Vec3(10, 7, kHeight), some, &rng);
    item.Push(0.1 * k, Fix(obs), obs.data(), static_cast<int>(obs.size()));
    ASSERT_LE(item.links(), 12);
  }
  EXPECT_EQ(item.moves(), 0);
  EXPECT_LT((item.Estimate()->pos - Vec3(10, 7, kHeight)).head<2>().norm(), 0.2);
}

TEST(ShelfLevel, IsTheHighestLevelAtOrBelowTheHeight) {
  Shelf s;
  s.height = 5.0;
  s.levels = {0.0, 1.2, 2.4, 3.6};
  // An item 0.3 m above level 2 (2.7 m) is on level 2; 1.1 m is within the 0.15 m tolerance of
  // level 1; 0.9 m is not.
  EXPECT_EQ(ShelfLevel(s, 2.7, 0.15), 2);
  EXPECT_EQ(ShelfLevel(s, 1.1, 0.15), 1);
  EXPECT_EQ(ShelfLevel(s, 0.9, 0.15), 0);
  EXPECT_EQ(ShelfLevel(s, 4.4, 0.15), 3);
  s.levels.clear();
  EXPECT_FALSE(ShelfLevel(s, 1.0, 0.15).has_value());
}

}  // namespace
}  // namespace rtls::core
