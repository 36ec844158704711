// The JSON writer under every wire shape (server/json_writer.h) and a few shapes of server/wire.h
// that the integration tests do not reach (overloaded, db_unhealthy, an empty track page).
#include "server/wire.h"

#include <gtest/gtest.h>

#include <limits>
#include <nlohmann/json.hpp>
#include <string>

#include "server/json_writer.h"

namespace rtls::server {
namespace {

using nlohmann::json;

TEST(JsonWriter, PutsCommasBetweenMembersAndElementsAtEveryDepth) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("a").Int(1).Key("b").BeginArray().Int(1).BeginObject().EndObject();
  w.BeginArray().EndArray().String("x").EndArray().Key("c").Null().EndObject();
  EXPECT_EQ(out, R"({"a":1,"b":[1,{},[],"x"],"c":null})");
  EXPECT_EQ(w.depth(), 0);
}

TEST(JsonWriter, WritesIntegersAsIntegersAndNonFiniteNumbersAsNull) {
  std::string out;
  JsonWriter w(&out);
  w.BeginArray().Int(5000).Number(5000.0).Number(0.125).Number(
      std::numeric_limits<double>::infinity());
  w.Int(-1).EndArray();
  EXPECT_EQ(out, "[5000,5000,0.125,null,-1]");
  const json j = json::parse(out);
  EXPECT_TRUE(j[0].is_number_integer());
  EXPECT_TRUE(j[3].is_null());
}

TEST(JsonWriter, EscapesStringsAndKeys) {
  std::string out;
  JsonWriter(&out).BeginObject().Key("k\"ey").String("a\nb\\c").EndObject();
  const json j = json::parse(out);
  EXPECT_EQ(j.at("k\"ey"), "a\nb\\c");
}

TEST(JsonWriter, SplicesRawElementsAndKeepsItsCommasAfterThem) {
  std::string out;
  JsonWriter w(&out);
  w.BeginArray().Int(0);
  w.RawElements([](std::string* o) {
    o->append("1,2");
    return 2;
  });
  w.RawElements([](std::string*) { return 0; });  // nothing: no stray comma
  w.Int(3).EndArray();
  EXPECT_EQ(out, "[0,1,2,3]");
}

TEST(Wire, TrackBodyHasTagPointsAndNextAndNullWhenExhausted) {
  std::string body;
  AppendTrackJson(
      "agv-1",
      [](std::string*) {
        return TrackPoints{0, std::nullopt};
      },
      &body);
  EXPECT_EQ(body, R"({"tag":"agv-1","points":[],"next":null})");
  body.clear();
  AppendTrackJson(
      "agv-1",
      [](std::string* o) {
        o->append("{\"t\":1},{\"t\":2}");
        return TrackPoints{2, 3.5};
      },
      &body);
  EXPECT_EQ(body, R"({"tag":"agv-1","points":[{"t":1},{"t":2}],"next":3.5})");
}

TEST(Wire, ErrorShapesCarryTheirExtraFieldsAsIntegers) {
  const json overloaded = json::parse(OverloadedJson("overloaded: full", 1));
  EXPECT_EQ(overloaded.at("code"), "overloaded");
  EXPECT_TRUE(overloaded.at("retry_after_s").is_number_integer());
  const json db = json::parse(DbUnhealthyJson("db: disk I/O error", 10));
  EXPECT_EQ(db.at("code"), "db_unhealthy");
  EXPECT_EQ(db.at("db_code"), 10);
  const json bad = json::parse(BadParameterJson("from: \"x\" is not a number", "from"));
  EXPECT_EQ(bad.at("param"), "from");
  EXPECT_EQ(bad.at("code"), "bad_parameter");
}

TEST(Wire, ItemWritesAMissingShelfAndZoneAsNull) {
  core::ItemEstimate item;
  item.pos = core::Vec3(1, 2, 0.5);
  item.sigma = 0.1;
  item.since = 1765600000.0;
  const json j = json::parse(ItemJson(item));
  EXPECT_TRUE(j.at("shelf").is_null());
  EXPECT_TRUE(j.at("zone").is_null());
  EXPECT_EQ(j.at("pos").size(), 3u);
}

TEST(Wire, AccuracyGridRoundsCellsToATenthOfAMillimetreAndWritesNoBoundAsNull) {
  core::AccuracyGrid g;
  g.origin = core::Vec2(0.25, -1.0);
  g.step = 0.5;
  g.nx = 3;
  g.ny = 1;
  g.rmse = {0.123456, -1.0, 2.0};
  g.cep95 = {0.3, -1.0, 4.00004};
  g.cells = 3;
  g.covered = 2;
  g.mean_rmse = 1.061728;
  g.mean_cep95 = 2.15;
  core::Site site;
  site.tag_height = 1.2;
  const core::PredictionOptions prediction;
  // 0.123456 m to 0.1 mm: 0.1235; 4.00004 -> 4.
  EXPECT_EQ(
      AccuracyGridJson(g, "", site, prediction),
      R"({"zone":null,"origin":[0.25,-1],"step":0.5,"nx":3,"ny":1,"height":1.2,"model":"toa",)"
      R"("max_range":40,"max_links":6,"line_of_sight":true,"cells":3,"covered":2,)"
      R"("mean_rmse":1.061728,"mean_cep95":2.15,"rmse":[0.1235,null,2],"cep95":[0.3,null,4]})");
  EXPECT_EQ(json::parse(AccuracyGridJson(g, "Z1", site, prediction)).at("zone"), "Z1");
}

}  // namespace
}  // namespace rtls::server
