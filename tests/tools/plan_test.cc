// The anchor planner on the demo warehouse (config/demo-warehouse.json): remove the anchors of one
// aisle block and let the planner put that many back.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "core/site.h"
#include "tools/plan/planner.h"

namespace rtls::plan {
namespace {

core::Site Demo() {
  std::ifstream in(std::string(RTLS_SOURCE_DIR) + "/config/demo-warehouse.json");
  std::stringstream text;
  text << in.rdbuf();
  core::Site site;
  const core::Status s = core::ParseSite(text.str(), &site);
  EXPECT_TRUE(s.ok()) << s.message();
  return site;
}

const ZoneAccuracy& ZoneOf(const std::vector<ZoneAccuracy>& zones, const std::string& id) {
  for (const auto& z : zones) {
    if (z.id == id) return z;
  }
  static const ZoneAccuracy none;
  ADD_FAILURE() << "no zone " << id;
  return none;
}

// The south-west aisle block (zone Z4, x 6.4-38.8, y 2.4-24): its aisle anchors A01-A06 S and B.
core::Site WithoutSouthWestBlock(const core::Site& site, int* removed) {
  core::Site out = site;
  out.anchors.clear();
  *removed = 0;
  for (const core::Anchor& a : site.anchors) {
    const bool block = a.id.size() == 4 && a.id[0] == 'A' && a.id.substr(1, 2) <= "06" &&
                       (a.id[3] == 'S' || a.id[3] == 'B');
    if (block) {
      ++*removed;
    } else {
      out.anchors.push_back(a);
    }
  }
  return out;
}

TEST(Planner, RestoresARemovedAisleBlockToWithinTenPercentOfTheOriginalLayout) {
  const core::Site original = Demo();
  int removed = 0;
  const core::Site damaged = WithoutSouthWestBlock(original, &removed);
  ASSERT_EQ(removed, 12);
  PlanOptions options;
  options.add = removed;
  const auto t0 = std::chrono::steady_clock::now();
  PlanResult result;
  const core::Status s = PlanAnchors(damaged, options, &result);
  ASSERT_TRUE(s.ok()) << s.message();
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const ZoneAccuracy orig = ZoneOf(PredictZones(original, options.prediction), "Z4");
  const ZoneAccuracy before = ZoneOf(result.before, "Z4");
  const ZoneAccuracy after = ZoneOf(result.after, "Z4");
  std::printf(
      "demo-warehouse Z4: original cep95 %.3f m (%.0f %% covered); without 12 anchors %.3f m "
      "(%.0f %%); planned (%zu added from %zu candidates, %.1f s) %.3f m (%.0f %%)\n",
      orig.cep95, 100 * orig.coverage, before.cep95, 100 * before.coverage, result.added.size(),
      result.candidates.size(), secs, after.cep95, 100 * after.coverage);
  // Removing the block costs accuracy there (the wall and cross-aisle anchors keep it covered).
  EXPECT_GT(before.cep95, 1.2 * orig.cep95);
  EXPECT_GE(after.coverage, orig.coverage - 1e-9);
  EXPECT_LE(after.cep95, 1.10 * orig.cep95);
  EXPECT_LE(static_cast<int>(result.added.size()), removed);
  EXPECT_LT(result.objective_after, result.objective_before);
  // The site file keeps every old anchor and adds the proposed ones.
  EXPECT_EQ(result.site.anchors.size(), damaged.anchors.size() + result.added.size());
  EXPECT_TRUE(core::ValidateSite(result.site).ok());
}

TEST(Planner, StopsAtTheTargetWithFewerAnchors) {
  const core::Site original = Demo();
  int removed = 0;
  const core::Site damaged = WithoutSouthWestBlock(original, &removed);
  PlanOptions options;
  options.add = removed;
  // Every zone's predicted CEP95 at most the worst zone's of the original layout + 5 cm.
  double worst = 0.0;
  for (const auto& z : PredictZones(original, options.prediction)) worst = std::max(worst, z.cep95);
  options.target_cep95 = worst + 0.05;
  PlanResult result;
  ASSERT_TRUE(PlanAnchors(damaged, options, &result).ok());
  bool met = true;
  for (const auto& z : result.after) {
    if (z.cep95 <= options.target_cep95) continue;
    met = false;
    // The target may not be reachable with `add` anchors; then all of them were used.
    EXPECT_EQ(static_cast<int>(result.added.size()), options.add) << z.id;
  }
  std::printf("target %.3f m: %s with %zu of %d anchors\n", options.target_cep95,
              met ? "met" : "not met", result.added.size(), options.add);
  // Here it is met (with 3 of the 12 when this was written) and the planner stops there: one that
  // ignored the target would add all 12 and still pass the loop above.
  EXPECT_TRUE(met);
  EXPECT_LT(static_cast<int>(result.added.size()), options.add);
}

TEST(Planner, CandidatesLieOnTheWallsAndBesideTheRacksAtTheMountHeight) {
  const core::Site site = Demo();
  PlanOptions options;
  const auto candidates = CandidateMounts(site, options);
  ASSERT_FALSE(candidates.empty());
  int walls = 0, racks = 0;
  for (const auto& c : candidates) {
    EXPECT_DOUBLE_EQ(c.pos.z(), 8.0);  // the median anchor height of the demo site
    EXPECT_GE(c.pos.x(), site.bounds_min.x());
    EXPECT_LE(c.pos.x(), site.bounds_max.x());
    (c.where == "wall" ? walls : racks) += 1;
  }
  EXPECT_GT(walls, 20);
  EXPECT_GT(racks, 50);
}

TEST(Planner, RefusesBadOptionsNamingThem) {
  PlanOptions options;
  options.add = -1;
  PlanResult result;
  const core::Status s = PlanAnchors(Demo(), options, &result);
  EXPECT_FALSE(s.ok());
  EXPECT_NE(s.message().find("--add"), std::string::npos);
}

}  // namespace
}  // namespace rtls::plan
