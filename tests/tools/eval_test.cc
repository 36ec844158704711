// The short version of rtls-eval, asserting the targets the evaluation exists to show.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "test_util.h"
#include "tools/eval/experiments.h"

namespace rtls::eval {
namespace {

core::Site Load(const std::string& name) {
  std::ifstream in(rtls::testing::SourceFile("config/" + name));
  std::stringstream text;
  text << in.rdbuf();
  core::Site site;
  const core::Status st = core::ParseSite(text.str(), &site);
  EXPECT_TRUE(st.ok()) << name << ": " << st.message();
  return site;
}

EvalOptions Quick() {
  EvalOptions o;
  o.quick = true;
  o.seed = 1;
  return o;
}

TEST(Evaluation, DoubleSidedRangingKeepsNinetyFivePercentWithin100mm) {
  const RangingResult r = RunRanging(Quick());
  ASSERT_EQ(r.distance.size(), 6u);
  for (size_t i = 0; i < r.distance.size(); ++i) {
    // The paper: SDS-TWR >= 95.4 % within 100 mm at every distance, TWR < 70 %.
    EXPECT_GE(r.sds_within_100mm[i], 0.95) << r.distance[i] << " m";
    EXPECT_GE(r.ads_within_100mm[i], 0.95) << r.distance[i] << " m";
    EXPECT_LT(r.ss_within_100mm[i], r.sds_within_100mm[i]) << r.distance[i] << " m";
  }
}

TEST(Evaluation, TrackerAtLeastHalvesThePapersDynamicDeviation) {
  const DynamicResult r = RunDynamic(Load("agri-warehouse.json"), Quick());
  ASSERT_GE(r.paper_mean.size(), 5u);
  double paper = 0.0, ours = 0.0;
  for (size_t i = 0; i < r.paper_mean.size(); ++i) {
    paper += r.paper_mean[i];
    ours += r.lane_mean[i];
    EXPECT_LE(r.lane_mean[i], 0.5 * r.paper_mean[i]) << "path " << i + 1;
  }
  EXPECT_LE(ours, 0.5 * paper);
}

TEST(Evaluation, StaticItemsComeWithinTwelveTenthsOfTheirBatchBound) {
  const ItemsResult r = RunItems(Load("agri-warehouse.json"), Quick());
  ASSERT_GT(r.crb, 0.0);
  EXPECT_LE(r.rmse, 1.2 * r.crb);
}

TEST(Evaluation, GreenhouseTrackerPutsEightyPercentOfFixesWithin8cm) {
  const GreenhouseDynamicResult r = RunGreenhouseDynamic(Load("greenhouse.json"), Quick());
  ASSERT_EQ(r.speed.size(), 3u);
  for (size_t i = 0; i < r.speed.size(); ++i) {
    EXPECT_GE(r.tracker_within8[i], 0.8) << r.speed[i] << " m/s";
    EXPECT_GT(r.tracker_within8[i], r.projection_within8[i]) << r.speed[i] << " m/s";
  }
}

TEST(Evaluation, RobustBatchBeatsKMeansOnTheGreenhousePoints) {
  const GreenhouseStaticResult r = RunGreenhouseStatic(Load("greenhouse.json"), Quick());
  EXPECT_GT(r.batch_mean_error, 0.0);
  EXPECT_LE(r.batch_mean_error, r.kmeans_mean_error);
}

}  // namespace
}  // namespace rtls::eval
