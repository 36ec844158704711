// Anchor self-survey from anchor-to-anchor ranges: seeded simulations of a 60 x 46 m hall with 20
// anchors, and the real anchor-to-anchor ranges of the AAU CNS recording (cnspy-anchor-ranges).
#include "core/batch/anchor_survey.h"

#include <gtest/gtest.h>

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "test_util.h"

namespace rtls::core {
namespace {

struct Scenario {
  std::vector<Vec3> truth;
  std::vector<Vec3> site;  // what the site file says: truth moved, except the surveyed anchors
  std::vector<bool> fixed;
  std::vector<double> delay;
  std::vector<AnchorRangeSample> ranges;
};

// 20 anchors on a 5 x 4 grid over 60 x 46 m (columns and walls, mounted at 2.5-4.5 m), the corner
// ones (0, 4, 15) surveyed. Every other anchor's site position is off by up to `move_xy`
// horizontally and `move_z` vertically. Every pair within 40 m ranges `per_pair` times each way:
// d = |a_i - a_j| + delta_i + delta_j + N(0, sigma^2), delays uniform in [0, max_delay].
Scenario Simulate(double move_xy, double move_z, double sigma, double max_delay, int per_pair,
                  std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  std::normal_distribution<double> noise(0.0, sigma);
  Scenario s;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 5; ++c) {
      const double z = 2.5 + 2.0 * u01(rng);
      s.truth.emplace_back(1.0 + 14.5 * c + (u01(rng) - 0.5), 1.0 + 14.6 * r + (u01(rng) - 0.5), z);
    }
  }
  const std::size_t m = s.truth.size();
  s.fixed.assign(m, false);
  s.fixed[0] = s.fixed[4] = s.fixed[15] = true;
  for (std::size_t j = 0; j < m; ++j) {
    Vec3 p = s.truth[j];
    if (!s.fixed[j]) {
      const double ang = 2.0 * M_PI * u01(rng), rad = move_xy * std::sqrt(u01(rng));
      p += Vec3(rad * std::cos(ang), rad * std::sin(ang), move_z * (2.0 * u01(rng) - 1.0));
    }
    s.site.push_back(p);
    s.delay.push_back(max_delay * u01(rng));
  }
  for (std::size_t i = 0; i < m; ++i) {
    for (std::size_t j = 0; j < m; ++j) {
      const double d = (s.truth[i] - s.truth[j]).norm();
      if (i == j || d > 40.0) continue;
      for (int k = 0; k < per_pair; ++k) {
        s.ranges.push_back(
            {static_cast<int>(i), static_cast<int>(j), d + s.delay[i] + s.delay[j] + noise(rng)});
      }
    }
  }
  return s;
}

double Rmse(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  double sq = 0.0;
  for (std::size_t j = 0; j < a.size(); ++j) sq += (a[j] - b[j]).squaredNorm();
  return std::sqrt(sq / static_cast<double>(a.size()));
}

double RmseXy(const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  double sq = 0.0;
  for (std::size_t j = 0; j < a.size(); ++j) sq += (a[j] - b[j]).head<2>().squaredNorm();
  return std::sqrt(sq / static_cast<double>(a.size()));
}

TEST(AnchorSurvey, PutsTwentyMovedAnchorsBackWithinFiveCentimetresFromThreeSurveyedPoints) {
  // Moved by up to 0.5 m horizontally (remounted at the same, measured, height: a 5 cm height
  // prior); 5 cm range noise; antenna delays up to 30 cm.
  const Scenario s = Simulate(0.5, 0.0, 0.05, 0.30, 20, 17);
  const double rmse_site = Rmse(s.site, s.truth);
  SurveyOptions options;
  options.height_prior_sigma = 0.05;
  const AnchorSurvey out = SurveyAnchors(s.site, s.fixed, s.ranges, options);
  ASSERT_TRUE(out.ok()) << out.message;
  const double rmse = Rmse(out.pos, s.truth);
  double delay_err = 0.0;
  for (std::size_t j = 0; j < s.delay.size(); ++j)
    delay_err = std::max(delay_err, std::abs(out.delay[j] - s.delay[j]));
  std::printf(
      "survey sim seed 17: site file RMSE %.3f m -> surveyed %.4f m (3D); max delay error %.4f m; "
      "residual rms %.3f -> %.4f m over %d ranges\n",
      rmse_site, rmse, delay_err, out.rms_before, out.rms_after, out.ranges_used);
  EXPECT_GT(rmse_site, 0.2);  // the site file is decimetres off
  EXPECT_LT(rmse, 0.05);
  // The residuals are the ranges' noise once the delays are in: 5 cm.
  EXPECT_NEAR(out.rms_after, 0.05, 0.005);
  EXPECT_LT(delay_err, 0.05);
}

TEST(AnchorSurvey, MovedInThreeDimensionsTheyComeBackWithinFiveCentimetresHorizontally) {
  // Moved by up to 0.5 m horizontally and 0.3 m vertically, no height prior: anchors at 2.5-4.5 m
  // that range over 10-40 m see each other's height only through (z_i - z_j) / d, so z stays
  // decimetres off (and its reported sigma says so: see the covariance test), x and y do not.
  const Scenario s = Simulate(0.5, 0.3, 0.05, 0.30, 20, 19);
  const AnchorSurvey out = SurveyAnchors(s.site, s.fixed, s.ranges, SurveyOptions{});
  ASSERT_TRUE(out.ok()) << out.message;
  double sigma_z = 0.0;
  for (std::size_t j = 0; j < s.truth.size(); ++j)
    sigma_z = std::max(sigma_z, std::sqrt(out.cov[j](2, 2)));
  std::printf(
      "survey sim seed 19 (3D moves): xy RMSE %.3f -> %.4f m; 3D %.3f -> %.3f m; largest sigma_z "
      "%.3f m\n",
      RmseXy(s.site, s.truth), RmseXy(out.pos, s.truth), Rmse(s.site, s.truth),
      Rmse(out.pos, s.truth), sigma_z);
  EXPECT_LT(RmseXy(out.pos, s.truth), 0.05);
  EXPECT_GT(sigma_z, 0.05);  // the weak direction is reported as weak
}

TEST(AnchorSurvey, ReportedCovarianceMatchesTheActualErrorOverSeeds) {
  // Mean of e^T C^-1 e over the solved anchors is 3 (a chi^2 with 3 dof) when the covariance is
  // right; accept [1.5, 6] over 5 seeds x 17 anchors (a covariance off by 2x in variance fails).
  double nees = 0.0;
  int n = 0;
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    const Scenario s = Simulate(0.5, 0.3, 0.05, 0.30, 5, seed);
    const AnchorSurvey out = SurveyAnchors(s.site, s.fixed, s.ranges, SurveyOptions{});
    ASSERT_TRUE(out.ok()) << out.message;
    for (std::size_t j = 0; j < s.truth.size(); ++j) {
      if (s.fixed[j]) {
        EXPECT_EQ(out.pos[j], s.site[j]);  // surveyed anchors stay where they are
        continue;
      }
      const Vec3 e = out.pos[j] - s.truth[j];
      nees += e.dot(out.cov[j].inverse() * e);
      ++n;
    }
  }
  nees /= n;
  EXPECT_GT(nees, 1.5);
  EXPECT_LT(nees, 6.0);
}

TEST(AnchorSurvey, WithoutTheDelaysTheSameRangesLeaveDecimetreErrors) {
  const Scenario s = Simulate(0.5, 0.0, 0.05, 0.30, 20, 17);
  SurveyOptions options;
  options.estimate_delays = false;
  options.height_prior_sigma = 0.05;
  const AnchorSurvey out = SurveyAnchors(s.site, s.fixed, s.ranges, options);
  ASSERT_TRUE(out.ok()) << out.message;
  // Delays of 0-30 cm add 0-60 cm to a link: the best fit without them is off by decimetres and
  // its residuals are well above the 5 cm noise.
  EXPECT_GT(Rmse(out.pos, s.truth), 0.10);
  EXPECT_GT(out.rms_after, 0.07);
}

TEST(AnchorSurvey, OriginAxisAndPlaneFixTheFrameWithoutSurveyedPoints) {
  Scenario s = Simulate(0.5, 0.0, 0.05, 0.30, 20, 23);
  // Origin anchor 0 where it is; anchor 4 somewhere on its axis, 15 in its plane: give them their
  // true positions (the frame the site declares) and nothing surveyed.
  const std::vector<bool> none(s.truth.size(), false);
  SurveyOptions options;
  options.gauge = {0, 4, 15};
  options.height_prior_sigma = 0.05;
  const AnchorSurvey out = SurveyAnchors(s.site, none, s.ranges, options);
  ASSERT_TRUE(out.ok()) << out.message;
  EXPECT_LT(Rmse(out.pos, s.truth), 0.05);
  EXPECT_EQ(out.pos[0], s.site[0]);
}

TEST(AnchorSurvey, RefusesAFrameWithFewerThanThreeSurveyedPointsNamingTheGauge) {
  const Scenario s = Simulate(0.5, 0.1, 0.05, 0.30, 2, 3);
  std::vector<bool> two(s.truth.size(), false);
  two[0] = two[4] = true;
  const AnchorSurvey out = SurveyAnchors(s.site, two, s.ranges, SurveyOptions{});
  EXPECT_EQ(out.status, SolveStatus::kInvalidInput);
  EXPECT_NE(out.message.find("gauge"), std::string::npos) << out.message;
  SurveyOptions same;
  same.gauge = {0, 0, 4};
  EXPECT_EQ(SurveyAnchors(s.site, two, s.ranges, same).status, SolveStatus::kInvalidInput);
}

TEST(AnchorSurvey, DropsWildRangesBeforeTheSolve) {
  Scenario s = Simulate(0.5, 0.0, 0.05, 0.30, 20, 5);
  s.ranges.push_back({1, 2, 87000.0});
  s.ranges.push_back({2, 1, -3.0});  // not positive: skipped
  s.ranges.push_back({3, 3, 1.0});   // to itself: skipped
  s.ranges.push_back({3, 99, 1.0});  // no such anchor: skipped
  SurveyOptions options;
  options.height_prior_sigma = 0.05;
  const AnchorSurvey out = SurveyAnchors(s.site, s.fixed, s.ranges, options);
  ASSERT_TRUE(out.ok()) << out.message;
  EXPECT_EQ(out.ranges_gated, 1);
  EXPECT_LT(Rmse(out.pos, s.truth), 0.05);
}

// --- the real recording -------------------------------------------------------------------------

std::string DataDir() { return ::rtls::testing::DataDir() + "/cnspy-anchor-ranges"; }

// The anchor-anchor rows of one node's ranges file: UWB_ID1 (1-3) measured UWB_ID2 (1-3).
bool ReadAnchorRanges(const std::string& path, std::vector<AnchorRangeSample>* out) {
  std::ifstream in(path);
  if (!in) return false;
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    std::stringstream row(line);
    std::string t, raw, corr, r, id1, id2;
    std::getline(row, t, ',');
    std::getline(row, raw, ',');
    std::getline(row, corr, ',');
    std::getline(row, r, ',');
    std::getline(row, id1, ',');
    std::getline(row, id2, ',');
    const int a = std::stoi(id1), b = std::stoi(id2);
    if (a < 1 || b < 1) continue;  // the drone (id 0)
    out->push_back({a - 1, b - 1, std::stod(raw)});
  }
  return true;
}

TEST(AnchorSurveyReal, DelaysExplainTheCnspyAnchorsDisagreementWithTheirSurveyAtTheRangesNoise) {
  std::vector<AnchorRangeSample> ranges;
  for (const char* f : {"a01", "a02", "a03"}) {
    if (!ReadAnchorRanges(DataDir() + "/loiter2/" + f + "_ranges.csv", &ranges)) {
      GTEST_SKIP() << DataDir() << " not found (../shared/data/cnspy-anchor-ranges)";
    }
  }
  // config.yaml's surveyed positions; all three surveyed.
  const std::vector<Vec3> surveyed = {
      {-1.306, -4.146, 0.662}, {1.748, -4.173, 1.878}, {2.928, 2.47, 2.153}};
  const AnchorSurvey out = SurveyAnchors(surveyed, {true, true, true}, ranges, SurveyOptions{});
  ASSERT_TRUE(out.ok()) << out.message;
  // The ranges' own noise: spread of each directed pair's samples about that pair's median (after
  // the same 1 m gate), pooled.
  std::map<std::pair<int, int>, std::vector<double>> directed;
  for (const auto& r : ranges) directed[{r.from, r.to}].push_back(r.d);
  double sq = 0.0;
  int n = 0;
  for (auto& [key, v] : directed) {
    std::vector<double> w = v;
    std::nth_element(w.begin(), w.begin() + static_cast<std::ptrdiff_t>(w.size() / 2), w.end());
    const double med = w[w.size() / 2];
    for (double d : v) {
      if (std::abs(d - med) > 1.0) continue;
      sq += (d - med) * (d - med);
      ++n;
    }
  }
  const double noise = std::sqrt(sq / n);
  std::printf(
      "cnspy: %d ranges (%d gated); vs survey rms %.3f m; after delays %.4f m; ranges' own "
      "spread %.4f m; delays %.3f %.3f %.3f m (+- %.3f)\n",
      out.ranges_used, out.ranges_gated, out.rms_before, out.rms_after, noise, out.delay[0],
      out.delay[1], out.delay[2], out.delay_sigma[0]);
  for (const auto& p : out.pairs) {
    std::printf("  pair %d-%d: %d ranges, mean %+.3f m vs survey, %+.4f m after\n", p.a + 1,
                p.b + 1, p.n, p.before, p.after);
  }
  // The README: the pairs disagree with the survey by -0.41, +0.15, -0.19 m.
  EXPECT_GT(out.rms_before, 0.2);
  // After the delays: within 10 % (+ 2 mm) of the ranges' own spread (the two directions of a
  // pair differ by ~1 cm, which no per-anchor delay can take out).
  EXPECT_LT(out.rms_after, 1.1 * noise + 0.002);
  for (const auto& p : out.pairs) EXPECT_LT(std::abs(p.after), 0.01);
}

}  // namespace
}  // namespace rtls::core
