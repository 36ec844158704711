// core/fix_json.h is db/'s and the server's one Fix encoder; it is tested here beside its main
// user, the NDJSON export.
#include "core/fix_json.h"

#include <gtest/gtest.h>

#include <limits>
#include <nlohmann/json.hpp>

#include "db_test_util.h"

namespace rtls::core {
namespace {

TEST(FixJson, EncodesTheContractsFixWithItsMembersInOrder) {
  Fix f;
  f.tag = "agv-1";
  f.t = 1765600000.125;
  f.pos = Vec3(12.31, 7.02, 0.6);
  f.cov << 0.0009, 0.0001, 0, 0.0001, 0.0011, 0, 0, 0, 0;
  f.zone = "Z1";
  f.anchors = 5;
  f.rejected = {"BS4"};
  f.residual = 0.021;
  f.source = FixSource::kRanges;
  f.filtered = true;
  EXPECT_EQ(FixToJson(f),
            R"({"tag":"agv-1","t":1765600000.125,"x":12.31,"y":7.02,"z":0.6,)"
            R"("cov":[0.0009,0.0001,0.0011],"zone":"Z1","anchors":5,"rejected":["BS4"],)"
            R"("residual":0.021,"source":"ranges","filtered":true})");
}

TEST(FixJson, NumbersReadBackToTheSameDouble) {
  Fix f = db::testing::SampleFix("a", 1765600000.000001, 3);
  f.pos.x() = 0.1 + 0.2;  // 0.30000000000000004: shortest round-trip keeps every bit
  const nlohmann::json j = nlohmann::json::parse(FixToJson(f));
  EXPECT_EQ(j["t"].get<double>(), f.t);
  EXPECT_EQ(j["x"].get<double>(), f.pos.x());
  EXPECT_EQ(j["cov"][2].get<double>(), f.cov(1, 1));
  EXPECT_EQ(j["residual"].get<double>(), f.residual);
}

TEST(FixJson, NoZoneIsNullAndNonFiniteNumbersAreNull) {
  Fix f;
  f.tag = "a";
  f.residual = std::numeric_limits<double>::quiet_NaN();
  f.pos.x() = std::numeric_limits<double>::infinity();
  const nlohmann::json j = nlohmann::json::parse(FixToJson(f));
  EXPECT_TRUE(j["zone"].is_null());
  EXPECT_TRUE(j["residual"].is_null());
  EXPECT_TRUE(j["x"].is_null());
  EXPECT_TRUE(j["rejected"].is_array());
  EXPECT_TRUE(j["rejected"].empty());
}

TEST(FixJson, StringsAreEscaped) {
  std::string out;
  AppendJsonString("a\"b\\c\nd\x01", &out);
  EXPECT_EQ(out, R"("a\"b\\c\nd\u0001")");
  EXPECT_EQ(nlohmann::json::parse(out).get<std::string>(), "a\"b\\c\nd\x01");
}

}  // namespace
}  // namespace rtls::core
