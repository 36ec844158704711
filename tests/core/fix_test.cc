#include "core/fix.h"

#include <gtest/gtest.h>

#include "core/fix_json.h"
#include "core/solution.h"

namespace rtls::core {
namespace {

TEST(FixSource, NamesAreTheContractsWords) {
  EXPECT_STREQ(FixSourceName(FixSource::kRanges), "ranges");
  EXPECT_STREQ(FixSourceName(FixSource::kTwr), "twr");
  EXPECT_STREQ(FixSourceName(FixSource::kTdoa), "tdoa");
}

TEST(SolveStatus, EveryStatusHasADistinctName) {
  EXPECT_STREQ(SolveStatusName(SolveStatus::kOk), "ok");
  EXPECT_STRNE(SolveStatusName(SolveStatus::kDegenerateGeometry),
               SolveStatusName(SolveStatus::kTooFewAnchors));
}

// Contract v1.1: a fix solved in 3D has "sigma_z" (after "z"), one at a known height has none.
TEST(FixJson, AFixSolvedIn3DCarriesSigmaZAndOneAtAKnownHeightHasNone) {
  Fix f;
  f.tag = "t";
  f.t = 1.5;
  f.pos = Vec3(1.0, 2.0, 0.75);
  f.cov << 0.0009, 0.0001, 0.0, 0.0001, 0.0011, 0.0, 0.0, 0.0, 0.0;
  EXPECT_EQ(FixToJson(f).find("sigma_z"), std::string::npos);
  EXPECT_FALSE(HasSigmaZ(f));
  f.cov(2, 2) = 0.0625;  // sigma_z = sqrt(0.0625) = 0.25 m
  EXPECT_TRUE(HasSigmaZ(f));
  EXPECT_NE(FixToJson(f).find(R"("z":0.75,"sigma_z":0.25,"cov":[0.0009,0.0001,0.0011])"),
            std::string::npos)
      << FixToJson(f);
  f.cov(2, 2) = 1e-320;  // subnormal: no height worth the name (and no exact square root back)
  EXPECT_FALSE(HasSigmaZ(f));
}

}  // namespace
}  // namespace rtls::core
