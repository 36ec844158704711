#include "core/fix.h"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace rtls::core
