// The wire codec: every report type of CONTRACT.md section 2, body shapes, limits, and the reply and
// error JSON.
#include "server/codec.h"

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <variant>

namespace rtls::server {
namespace {

core::Site TwoAnchorSite() {
  core::Site site;
  site.name = "t";
  for (const char* id : {"BS1", "BS2", "BS3"}) {
    core::Anchor a;
    a.id = id;
    site.anchors.push_back(a);
  }
  core::TagInfo tag;
  tag.id = "agv-1";
  tag.kind = core::TagKind::kAgv;
  site.tags.push_back(tag);
  return site;
}

DecodeResult Decode(std::string_view body, const core::Site* site = nullptr, bool ndjson = false) {
  DecodeContext context;
  context.site = site;
  return DecodeReports(body, ndjson, context);
}

TEST(Codec, DecodesARangesReportWithItsOptionalPowers) {
  const DecodeResult r = Decode(
      R"({"type":"ranges","tag":"agv-1","t":1765600000.125,
          "ranges":[{"anchor":"BS1","d":12.345,"rssi":-79.5,"fp_rssi":-82.0},{"anchor":"BS2","d":40.02}]})");
  ASSERT_EQ(r.error, DecodeError::kNone);
  ASSERT_EQ(r.measurements.size(), 1u);
  EXPECT_TRUE(r.rejected.empty());
  const auto& e = std::get<core::RangeEpoch>(r.measurements[0]);
  EXPECT_EQ(e.tag, "agv-1");
  EXPECT_DOUBLE_EQ(e.t, 1765600000.125);
  ASSERT_EQ(e.ranges.size(), 2u);
  EXPECT_EQ(e.ranges[0].anchor, "BS1");
  EXPECT_DOUBLE_EQ(e.ranges[0].d, 12.345);
  EXPECT_DOUBLE_EQ(*e.ranges[0].rssi, -79.5);
  EXPECT_DOUBLE_EQ(*e.ranges[0].fp_rssi, -82.0);
  EXPECT_FALSE(e.ranges[1].rssi.has_value());
}

TEST(Codec, DecodesDoubleSidedTwrInTicksAndSingleSidedInSeconds) {
  // ra - db = 1234 ticks each way: about 2.9 m at 15.65 ps a tick.
  const DecodeResult r = Decode(R"([
    {"type":"twr","tag":"agv-1","anchor":"BS1","t":1.5,"unit":"dwt",
     "ra":70001234,"db":70000000,"rb":70001234,"da":70000000},
    {"type":"twr","tag":"agv-1","anchor":"BS2","t":1.5,"unit":"s","ra":0.000300020,"db":0.000300000}])");
  ASSERT_EQ(r.error, DecodeError::kNone);
  ASSERT_EQ(r.measurements.size(), 2u) << (r.rejected.empty() ? "" : r.rejected[0].error);
  const auto& ds = std::get<core::TwrExchange>(r.measurements[0]);
  EXPECT_EQ(ds.unit, core::TimeUnit::kDwTicks);
  EXPECT_EQ(ds.anchor, "BS1");
  ASSERT_TRUE(ds.rb && ds.da);
  EXPECT_DOUBLE_EQ(*ds.rb, 70001234);
  const auto& ss = std::get<core::TwrExchange>(r.measurements[1]);
  EXPECT_EQ(ss.unit, core::TimeUnit::kSeconds);
  EXPECT_FALSE(ss.rb.has_value());
  EXPECT_FALSE(ss.da.has_value());
}

TEST(Codec, DecodesTdoaAsArrivalsAndAsPairs) {
  const DecodeResult r = Decode(R"([
    {"type":"tdoa","tag":"agv-1","t":2.0,"seq":17,
     "arrivals":[{"anchor":"BS1","toa":0.000123456789},{"anchor":"BS2","toa":0.000123470001}]},
    {"type":"tdoa","tag":"agv-1","t":2.0,"pairs":[{"a":"BS1","b":"BS2","dd":1.234}]}])");
  ASSERT_EQ(r.measurements.size(), 2u);
  const auto& arrivals = std::get<core::TdoaBlink>(r.measurements[0]);
  EXPECT_EQ(*arrivals.seq, 17u);
  ASSERT_EQ(arrivals.arrivals.size(), 2u);
  EXPECT_DOUBLE_EQ(arrivals.arrivals[1].toa, 0.000123470001);
  EXPECT_TRUE(arrivals.pairs.empty());
  const auto& pairs = std::get<core::TdoaBlink>(r.measurements[1]);
  ASSERT_EQ(pairs.pairs.size(), 1u);
  EXPECT_EQ(pairs.pairs[0].b, "BS2");
  EXPECT_DOUBLE_EQ(pairs.pairs[0].dd, 1.234);
}

TEST(Codec, RejectsABadReportByIndexNamingTheFieldAndKeepsTheOthers) {
  const DecodeResult r = Decode(R"([
    {"type":"ranges","tag":"agv-1","t":1,"ranges":[{"anchor":"BS1","d":1}]},
    {"type":"ranges","tag":"agv-1","t":1,"ranges":[{"anchor":"BS1","d":1},{"anchor":"BS2","d":"x"}]},
    {"type":"ranges","tag":"agv-1","t":2,"ranges":[{"anchor":"BS2","d":2}]}])");
  ASSERT_EQ(r.error, DecodeError::kNone);
  EXPECT_EQ(r.measurements.size(), 2u);
  ASSERT_EQ(r.rejected.size(), 1u);
  EXPECT_EQ(r.rejected[0].index, 1u);
  EXPECT_EQ(r.rejected[0].error, "[1].ranges[1].d: expected a finite number");
}

TEST(Codec, NamesEachKindOfBadField) {
  struct Case {
    const char* body;
    const char* error;
  };
  const Case cases[] = {
      {R"({"tag":"a","t":1})", "[0].type: missing (ranges, twr or tdoa)"},
      {R"({"type":"gps","tag":"a","t":1})", "[0].type: unknown report type \"gps\" (ranges, twr or tdoa)"},
      {R"({"type":"ranges","tag":"bad tag","t":1,"ranges":[{"anchor":"BS1","d":1}]})",
       "[0].tag: expected an id of 1-64 characters from [A-Za-z0-9._:-]"},
      {R"({"type":"ranges","tag":"a","ranges":[{"anchor":"BS1","d":1}]})", "[0].t: missing"},
      {R"({"type":"ranges","tag":"a","t":1,"ranges":[]})", "[0].ranges: expected at least one entry"},
      {R"({"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS9","d":1}]})",
       "[0].ranges[0].anchor: unknown anchor \"BS9\""},
      {R"({"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":1},{"anchor":"BS1","d":2}]})",
       "[0].ranges[1].anchor: anchor \"BS1\" given twice"},
      {R"({"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":-1}]})",
       "[0].ranges[0].d: expected a distance >= 0 m"},
      {R"({"type":"twr","tag":"a","anchor":"BS1","t":1,"unit":"ms","ra":1,"db":1})",
       "[0].unit: expected \"s\" or \"dwt\", got \"ms\""},
      {R"({"type":"twr","tag":"a","anchor":"BS1","t":1,"unit":"s","ra":0.001,"db":0.0009,"rb":0.001})",
       "[0].da: missing (rb and da come together: double-sided)"},
      {R"({"type":"tdoa","tag":"a","t":1})", "[0].arrivals: missing (arrivals or pairs)"},
      {R"({"type":"tdoa","tag":"a","t":1,"pairs":[{"a":"BS1","b":"BS1","dd":0}]})",
       "[0].pairs[0].b: the same anchor as a"},
      {R"({"type":"tdoa","tag":"a","t":1,"seq":-3,"pairs":[{"a":"BS1","b":"BS2","dd":0}]})",
       "[0].seq: expected an integer 0..4294967295"},
  };
  const core::Site site = TwoAnchorSite();
  for (const Case& c : cases) {
    const DecodeResult r = Decode(c.body, &site);
    ASSERT_EQ(r.rejected.size(), 1u) << c.body;
    EXPECT_EQ(r.rejected[0].error, c.error) << c.body;
  }
}

TEST(Codec, RefusesANumberBeyondTheDoubleRange) {
  // 1e999 overflows a double: nlohmann refuses the text, so the body is not (usable) JSON. Finite
  // numbers are all the contract allows either way.
  const DecodeResult r = Decode(R"({"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":1e999}]})");
  EXPECT_EQ(r.error, DecodeError::kNotJson);
  EXPECT_TRUE(r.measurements.empty());
}

TEST(Codec, RefusesATwrExchangeThatCoreRangingRefuses) {
  // A reply delay longer than the round trip (single-sided): a negative time of flight.
  const DecodeResult r =
      Decode(R"({"type":"twr","tag":"a","anchor":"BS1","t":1,"unit":"s","ra":0.0001,"db":0.0002})");
  ASSERT_EQ(r.rejected.size(), 1u);
  EXPECT_NE(r.rejected[0].error.find("[0]."), std::string::npos) << r.rejected[0].error;
}

TEST(Codec, StrictTagsRejectsTagsTheSiteDoesNotList) {
  const core::Site site = TwoAnchorSite();
  DecodeContext context;
  context.site = &site;
  context.strict_tags = true;
  const DecodeResult r = DecodeReports(
      R"([{"type":"ranges","tag":"agv-1","t":1,"ranges":[{"anchor":"BS1","d":1}]},
          {"type":"ranges","tag":"stranger","t":1,"ranges":[{"anchor":"BS1","d":1}]}])",
      false, context);
  EXPECT_EQ(r.measurements.size(), 1u);
  ASSERT_EQ(r.rejected.size(), 1u);
  EXPECT_EQ(r.rejected[0].index, 1u);
}

TEST(Codec, ABodyThatIsNotJsonAtAllIsAnError) {
  EXPECT_EQ(Decode("hello").error, DecodeError::kNotJson);
  EXPECT_EQ(Decode("").error, DecodeError::kNotJson);
  EXPECT_EQ(Decode("{\"type\":").error, DecodeError::kNotJson);
  EXPECT_EQ(Decode("42").error, DecodeError::kNotReports);
}

TEST(Codec, ReadsNdjsonByContentTypeAndByItsSeveralLines) {
  const std::string body =
      "{\"type\":\"ranges\",\"tag\":\"a\",\"t\":1,\"ranges\":[{\"anchor\":\"BS1\",\"d\":1}]}\n"
      "not json\n"
      "\n"
      "{\"type\":\"ranges\",\"tag\":\"b\",\"t\":1,\"ranges\":[{\"anchor\":\"BS1\",\"d\":1}]}\n";
  for (bool ndjson : {true, false}) {
    const DecodeResult r = Decode(body, nullptr, ndjson);
    ASSERT_EQ(r.error, DecodeError::kNone);
    EXPECT_EQ(r.measurements.size(), 2u);
    ASSERT_EQ(r.rejected.size(), 1u);
    EXPECT_EQ(r.rejected[0].index, 1u);
    EXPECT_EQ(r.rejected[0].error, "[1]: line is not valid JSON");
  }
  EXPECT_EQ(Decode("nope\nnope\n", nullptr, true).error, DecodeError::kNotJson);
}

TEST(Codec, EnforcesTheBodyAndReportCountLimits) {
  DecodeContext context;
  context.limits.max_body_bytes = 10;
  EXPECT_EQ(DecodeReports("[                 ]", false, context).error, DecodeError::kTooLarge);
  context.limits.max_body_bytes = 1 << 20;
  context.limits.max_reports = 2;
  EXPECT_EQ(DecodeReports("[{},{},{}]", false, context).error, DecodeError::kTooManyReports);
  EXPECT_EQ(DecodeReports("{}\n{}\n{}\n", true, context).error, DecodeError::kTooManyReports);
}

TEST(Codec, WritesTheIngestReplyAndErrorsAsTheContractShowsThem) {
  const auto reply = nlohmann::json::parse(IngestReplyJson(3, {{1, "[1].t: missing"}}));
  EXPECT_EQ(reply["accepted"], 3);
  EXPECT_EQ(reply["rejected"][0]["index"], 1);
  EXPECT_EQ(reply["rejected"][0]["error"], "[1].t: missing");
  const auto error = nlohmann::json::parse(ErrorJson("body: \"x\"", "invalid_json"));
  EXPECT_EQ(error["error"], "body: \"x\"");
  EXPECT_EQ(error["code"], "invalid_json");
}

TEST(Codec, WritesZoneStatsWithTheContractsKeys) {
  core::ZoneStats s;
  s.predicted_rmse = 0.035;
  s.measured.n = 3;
  s.measured.within = {{0.08, 0.97}, {0.15, 1.0}};
  s.fixes_per_s = 40.2;
  const auto j = nlohmann::json::parse(ZoneStatsJson(s));
  EXPECT_DOUBLE_EQ(j["predicted"]["rmse"].get<double>(), 0.035);
  EXPECT_EQ(j["measured"]["n"], 3);
  EXPECT_DOUBLE_EQ(j["measured"]["within"]["0.08"].get<double>(), 0.97);
  EXPECT_DOUBLE_EQ(j["measured"]["within"]["0.15"].get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(j["live"]["fixes_per_s"].get<double>(), 40.2);
  EXPECT_TRUE(j["live"].contains("outlier_share"));
}

TEST(Codec, WritesAnItemWithNullShelfAndZoneWhenNone) {
  core::ItemEstimate item;
  item.pos = core::Vec3(1, 2, 0.5);
  item.sigma = 0.02;
  item.since = 10;
  const auto j = nlohmann::json::parse(ItemJson(item));
  EXPECT_EQ(j["pos"].size(), 3u);
  EXPECT_TRUE(j["shelf"].is_null());
  EXPECT_TRUE(j["zone"].is_null());
}

}  // namespace
}  // namespace rtls::server
