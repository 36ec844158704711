// The Engine's height: tags solved in 3D are tracked in 3D (z and sigma_z published), tags under a
// ceiling of anchors get their height solved, and tags that range one anchor at a time are
// tracked through the range update with a fix at every range. Simulated, seeded.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

#include "core/engine.h"
#include "core/fix_json.h"
#include "core/toa_solver.h"

namespace rtls::core {
namespace {

Site MakeSite(const std::vector<Vec3>& anchors, double sigma, double tag_height = 1.0) {
  Site s;
  s.name = "sim";
  s.bounds_min = Vec2(-5, -5);
  s.bounds_max = Vec2(40, 40);
  s.tag_height = tag_height;
  for (size_t i = 0; i < anchors.size(); ++i) {
    s.anchors.push_back(Anchor{"A" + std::to_string(i), anchors[i], 0.0});
  }
  s.radio.range_sigma = sigma;
  return s;
}

// 8 anchors on two levels around an 8 x 6 m room (like the INRoL recording's).
std::vector<Vec3> TwoLevels() {
  return {{0, 0, 0.3}, {8, 0, 0.3}, {8, 6, 0.3}, {0, 6, 0.3},
          {0, 0, 2.4}, {8, 0, 2.4}, {8, 6, 2.4}, {0, 6, 2.4}};
}

// A smooth walk through the room, z between 0.6 and 2.2 m: ~0.6 m/s.
Vec3 Walk(double t) {
  return Vec3(4.0 + 2.5 * std::sin(0.21 * t), 3.0 + 1.8 * std::sin(0.29 * t + 1.0),
              1.4 + 0.8 * std::sin(0.17 * t));
}

Range R(const Site& site, size_t anchor, const Vec3& p, double noise) {
  Range r;
  r.anchor = site.anchors[anchor].id;
  r.d = (site.anchors[anchor].pos - p).norm() + noise;
  return r;
}

TEST(Engine3D, ATagSolvedIn3DIsTrackedIn3DAndPublishesItsHeightAndSigmaZ) {
  Site site = MakeSite(TwoLevels(), 0.05);
  site.tags.push_back(TagInfo{"fork", TagKind::kAgv, 0.6, std::nullopt});
  Engine engine(site);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> noise(0.0, 0.05);
  double z_sq = 0.0;
  int n3 = 0, n2 = 0;
  for (int k = 0; k < 300; ++k) {
    const double t = 1000.0 + 0.1 * k;
    const Vec3 p = Walk(0.1 * k);
    for (const std::string tag : {"free", "fork"}) {
      RangeEpoch e;
      e.tag = tag;
      e.t = t;
      const Vec3 truth = tag == "fork" ? Vec3(p.x(), p.y(), 0.6) : p;
      for (size_t a = 0; a < site.anchors.size(); ++a)
        e.ranges.push_back(R(site, a, truth, noise(rng)));
      EngineOutput out;
      ASSERT_TRUE(engine.Push(e, t, &out).ok());
      ASSERT_EQ(out.fixes.size(), 1u);
      const Fix& f = out.fixes[0];
      const std::string json = FixToJson(f);
      if (tag == "free") {
        EXPECT_GT(f.cov(2, 2), 0.0);
        EXPECT_NE(json.find("\"sigma_z\":"), std::string::npos) << json;
        if (k >= 20) {
          z_sq += (f.pos.z() - p.z()) * (f.pos.z() - p.z());
          ++n3;
        }
      } else {
        EXPECT_EQ(f.pos.z(), 0.6);  // a tag with a height stays at it
        EXPECT_EQ(f.cov(2, 2), 0.0);
        EXPECT_EQ(json.find("sigma_z"), std::string::npos) << json;
        ++n2;
      }
      EXPECT_TRUE(f.filtered);
    }
  }
  const double z_rmse = std::sqrt(z_sq / n3);
  std::printf("3D tag: height RMSE %.3f m over %d fixes\n", z_rmse, n3);
  EXPECT_LT(z_rmse, 0.05);  // 8 ranges of 5 cm, tracked: a few cm
  EXPECT_EQ(n2, 300);
}

// The acceptance suite's case: 4 anchors at one height (3 m), a tag moving in x, y and between
// 0.1 and 2.1 m high. A naive solve at the site's tag_height (1.0 m) turns the height error into
// slant-range errors in x, y; the Engine solves the height below the anchors and tracks in 3D.
TEST(Engine3D, UnderACeilingOfFourAnchorsTheHeightIsSolvedAndBeatsANaive2DSolve) {
  const std::vector<Vec3> anchors = {{0, 0, 3.0}, {12, 0, 3.0}, {12, 9, 3.0}, {0, 9, 3.0}};
  const double sigma = 0.05;
  const Site site = MakeSite(anchors, sigma, 1.0);
  Engine engine(site);
  std::mt19937_64 rng(11);
  std::normal_distribution<double> noise(0.0, sigma);
  std::vector<RangeObservation> obs(4);
  double ours_sq = 0.0, naive_sq = 0.0, z_sq = 0.0, sigma_z_sum = 0.0;
  int n = 0;
  for (int k = 0; k < 1200; ++k) {
    const double t = 5000.0 + 0.1 * k;
    const double s = 0.1 * k;
    const Vec3 p(6.0 + 4.5 * std::sin(0.13 * s), 4.5 + 3.3 * std::sin(0.19 * s + 0.5),
                 1.1 + 1.0 * std::sin(0.11 * s));  // z 0.1 .. 2.1 m
    RangeEpoch e;
    e.tag = "fork-1";
    e.t = t;
    for (size_t a = 0; a < anchors.size(); ++a) {
      e.ranges.push_back(R(site, a, p, noise(rng)));
      obs[a] = RangeObservation{anchors[a], e.ranges.back().d, sigma, false};
    }
    EngineOutput out;
    ASSERT_TRUE(engine.Push(e, t, &out).ok());
    const Solution naive = SolveToa2D(obs.data(), 4, site.tag_height, SolverOptions());
    if (k < 20 || out.fixes.empty() || !naive.ok()) continue;
    const Fix& f = out.fixes[0];
    ours_sq += (f.pos - p).head<2>().squaredNorm();
    naive_sq += (naive.pos - p).head<2>().squaredNorm();
    z_sq += (f.pos.z() - p.z()) * (f.pos.z() - p.z());
    sigma_z_sum += std::sqrt(f.cov(2, 2));
    ++n;
  }
  const double ours = std::sqrt(ours_sq / n), naive = std::sqrt(naive_sq / n);
  std::printf(
      "ceiling, 4 anchors at 3 m, tag 0.1-2.1 m: 2D RMSE ours %.3f m, naive 2D %.3f m; "
      "height RMSE %.3f m, mean sigma_z %.3f m (n %d)\n",
      ours, naive, std::sqrt(z_sq / n), sigma_z_sum / n, n);
  EXPECT_GT(n, 1100);
  EXPECT_LT(ours, 0.6 * naive);  // measured 0.040 vs 0.079 m (seed 11)
  EXPECT_LT(std::sqrt(z_sq / n), 0.6 * std::sqrt(1.0 / 3.0));  // truth's own spread about 1.1 m
}

// Round-robin TWR: one anchor a report, 8 anchors, ~170 ranges/s. Every report after the start
// gives a fix (range update at its own time), at least as accurate as grouping the same ranges
// into 0.2 s epochs. In 3D (no height) and in 2D (a tag with a height).
TEST(Engine3D, OneAnchorAtATimeUpdatesTheTrackAtEveryRangeAndBeatsEpochGrouping) {
  for (const bool three_d : {true, false}) {
    Site site = MakeSite(TwoLevels(), 0.08);
    if (!three_d) site.tags.push_back(TagInfo{"t", TagKind::kPerson, 1.2, std::nullopt});
    EngineOptions eo;
    eo.tracker.accel_sigma = 1.0;
    Engine single(site, eo), grouped(site, eo);
    std::mt19937_64 rng(17);
    std::normal_distribution<double> noise(0.0, 0.08);
    std::uniform_int_distribution<size_t> pick(0, site.anchors.size() - 1);
    auto truth = [&](double s) {
      Vec3 p = Walk(s);
      if (!three_d) p.z() = 1.2;
      return p;
    };
    double single_sq = 0.0, grouped_sq = 0.0;
    int reports = 0, single_fixes = 0, grouped_fixes = 0;
    RangeEpoch window;
    window.tag = "t";
    double window_start = 0.0;
    const double t0 = 2000.0;
    for (int k = 0; k < 170 * 60; ++k) {
      const double s = k / 170.0;
      const double t = t0 + s;
      const Vec3 p = truth(s);
      const Range r = R(site, pick(rng), p, noise(rng));
      RangeEpoch e;
      e.tag = "t";
      e.t = t;
      e.ranges = {r};
      EngineOutput out;
      ASSERT_TRUE(single.Push(e, t, &out).ok());
      ++reports;
      for (const Fix& f : out.fixes) {
        ++single_fixes;
        if (s > 2.0) single_sq += (f.pos - p).squaredNorm();
      }
      // 0.2 s epochs: the newest range of each anchor, at the window's last range time.
      if (window.ranges.empty()) window_start = s;
      bool replaced = false;
      for (Range& w : window.ranges) {
        if (w.anchor == r.anchor) {
          w = r;
          replaced = true;
        }
      }
      if (!replaced) window.ranges.push_back(r);
      window.t = t;
      if (s - window_start >= 0.2 - 1e-9) {
        EngineOutput gout;
        ASSERT_TRUE(grouped.Push(window, t, &gout).ok());
        for (const Fix& f : gout.fixes) {
          ++grouped_fixes;
          if (s > 2.0) grouped_sq += (f.pos - p).squaredNorm();
        }
        window.ranges.clear();
      }
    }
    const double single_rmse = std::sqrt(single_sq / single_fixes);
    const double grouped_rmse = std::sqrt(grouped_sq / grouped_fixes);
    std::printf(
        "%s one anchor a report: %d fixes of %d reports, RMSE %.3f m; 0.2 s epochs: %d "
        "fixes, RMSE %.3f m\n",
        three_d ? "3D" : "2D", single_fixes, reports, single_rmse, grouped_fixes, grouped_rmse);
    EXPECT_GE(single_fixes, static_cast<int>(0.98 * reports));
    EXPECT_LT(single_rmse, grouped_rmse);
    if (three_d) {
      const Fix* last = single.Latest("t");
      ASSERT_NE(last, nullptr);
      EXPECT_GT(last->cov(2, 2), 0.0);
    }
  }
}

}  // namespace
}  // namespace rtls::core
