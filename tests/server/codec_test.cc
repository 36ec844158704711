// The wire codec: every report type of CONTRACT.md section 2, body shapes, limits, and the reply
// and error JSON.
#include "server/codec.h"

#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>
#include <utility>
#include <variant>
#include <vector>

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
      {R"({"type":"gps","tag":"a","t":1})",
       "[0].type: unknown report type \"gps\" (ranges, twr or tdoa)"},
      {R"({"type":"ranges","tag":"bad tag","t":1,"ranges":[{"anchor":"BS1","d":1}]})",
       "[0].tag: expected an id of 1-64 characters from [A-Za-z0-9._:-]"},
      {R"({"type":"ranges","tag":"a","ranges":[{"anchor":"BS1","d":1}]})", "[0].t: missing"},
      {R"({"type":"ranges","tag":"a","t":1,"ranges":[]})",
       "[0].ranges: expected at least one entry"},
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
  const DecodeResult r =
      Decode(R"({"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":1e999}]})");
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

TEST(Codec, CountsReportsAndValuesBeforeBuildingAnyDom) {
  DecodeContext context;
  context.limits.max_reports = 3;
  context.limits.max_values_per_report = 16;
  DecodeResult r = DecodeReports("[{},{},{},{}]", false, context);
  EXPECT_EQ(r.error, DecodeError::kTooManyReports);
  EXPECT_EQ(r.message, "body: 4 reports, at most 3 per body (limits.max_reports_per_body)");
  // A report of more values than the limit is rejected alone, before it is parsed.
  std::string big = "{\"type\":\"ranges\",\"x\":[";
  for (int i = 0; i < 20; ++i) big += i ? ",{}" : "{}";
  big += "]}";
  r = DecodeReports("[" + big + ", 1]", false, context);
  ASSERT_EQ(r.error, DecodeError::kNone) << r.message;
  EXPECT_EQ(r.total, 2u);
  ASSERT_EQ(r.rejected.size(), 2u);
  EXPECT_EQ(r.rejected[0].error,
            "[0]: more than 16 JSON values in one report (limits.max_values_per_report)");
  r = DecodeReports(big, false, context);  // the body one report
  ASSERT_EQ(r.rejected.size(), 1u);
  EXPECT_EQ(r.total, 1u);
  std::string pretty = "{\n  \"type\": \"ranges\",\n  \"x\": [";
  for (int i = 0; i < 20; ++i) pretty += i ? ",\n    {}" : "\n    {}";
  pretty += "\n  ]\n}\n";
  r = DecodeReports(pretty, false, context);  // one report, pretty-printed
  ASSERT_EQ(r.rejected.size(), 1u) << r.message;
  EXPECT_NE(r.rejected[0].error.find("limits.max_values_per_report"), std::string::npos);
  r = DecodeReports("{}\n" + big + "\n", true, context);  // an NDJSON line
  ASSERT_EQ(r.rejected.size(), 2u);
  EXPECT_EQ(r.rejected[1].error,
            "[1]: more than 16 JSON values in one report (limits.max_values_per_report)");
  // Strings hide brackets and commas from the count.
  r = DecodeReports("[{\"tag\":\"[,,,,,,,,,,,,,,,,,,,,,,,,{\"}]", false, context);
  ASSERT_EQ(r.rejected.size(), 1u);
  EXPECT_EQ(r.rejected[0].error.find("max_values_per_report"), std::string::npos);
  // What is not one array bracket for bracket is not JSON, as before.
  for (const char* bad : {"[{}}", "[{},]", "[,{}]", "[{} {}]", "[{}] x", "[{\"a\":\"]", "[[{}]"}) {
    EXPECT_EQ(DecodeReports(bad, false, context).error, DecodeError::kNotJson) << bad;
  }
  EXPECT_EQ(DecodeReports("[]", false, context).total, 0u);
  EXPECT_EQ(DecodeReports(" [ ] ", false, context).error, DecodeError::kNone);
  EXPECT_EQ(DecodeReports("7", false, context).error, DecodeError::kNotReports);
  EXPECT_EQ(DecodeReports("[1,2]", false, context).rejected.size(), 2u);
}

// --- Input limits (issue #7): each names the field, or refuses the whole body with a 4xx code ---

TEST(CodecLimits, RejectsDistancesPowersAndTicksOutsidePlausibleRanges) {
  struct Case {
    const char* body;
    const char* error;
  };
  // Defaults: d <= 1000 m, powers -200..30 dBm, |dd| <= 1000 m, dwt ticks below 2^40.
  const Case cases[] = {
      {R"({"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":1000.5}]})",
       "[0].ranges[0].d: expected a distance <= 1000 m (limits.max_distance_m)"},
      {R"({"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":5,"rssi":-250}]})",
       "[0].ranges[0].rssi: expected a power in dBm, -200..30"},
      {R"({"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":5,"fp_rssi":80}]})",
       "[0].ranges[0].fp_rssi: expected a power in dBm, -200..30"},
      {R"({"type":"tdoa","tag":"a","t":1,"pairs":[{"a":"BS1","b":"BS2","dd":-1500}]})",
       "[0].pairs[0].dd: expected |dd| <= 1000 m (limits.max_distance_m)"},
      {R"({"type":"twr","tag":"a","anchor":"BS1","t":1,"unit":"dwt","ra":2e12,"db":70000000})",
       "[0].ra: expected DW1000 ticks, |value| < 1099511627776 (a 40-bit counter)"},
      {R"({"type":"twr","tag":"a","anchor":"BS1","t":1,"unit":"dwt","ra":71234567,"db":70000000,"rb":1,"da":-1e13})",
       "[0].da: expected DW1000 ticks, |value| < 1099511627776 (a 40-bit counter)"},
  };
  const core::Site site = TwoAnchorSite();
  for (const Case& c : cases) {
    const DecodeResult r = Decode(c.body, &site);
    ASSERT_EQ(r.rejected.size(), 1u) << c.body;
    EXPECT_EQ(r.rejected[0].error, c.error) << c.body;
    EXPECT_TRUE(r.measurements.empty()) << c.body;
  }
  // The same values just inside the limits are accepted.
  const DecodeResult ok = Decode(
      R"([{"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":1000,"rssi":-200,"fp_rssi":30}]},
          {"type":"tdoa","tag":"a","t":1,"pairs":[{"a":"BS1","b":"BS2","dd":-1000}]}])",
      &site);
  EXPECT_EQ(ok.measurements.size(), 2u) << (ok.rejected.empty() ? "" : ok.rejected[0].error);
}

TEST(CodecLimits, TheDistanceLimitIsASetting) {
  const core::Site site = TwoAnchorSite();
  DecodeContext context;
  context.site = &site;
  context.limits.max_distance_m = 50.0;
  const DecodeResult r = DecodeReports(
      R"({"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":60}]})", false, context);
  ASSERT_EQ(r.rejected.size(), 1u);
  EXPECT_EQ(r.rejected[0].error,
            "[0].ranges[0].d: expected a distance <= 50 m (limits.max_distance_m)");
}

TEST(CodecLimits, RejectsTimesTooFarAheadOrBehindTheReceiveClockWhenSet) {
  const core::Site site = TwoAnchorSite();
  DecodeContext context;
  context.site = &site;
  const std::string body =
      R"([{"type":"ranges","tag":"a","t":1000.0,"ranges":[{"anchor":"BS1","d":1}]},
          {"type":"ranges","tag":"a","t":1011.0,"ranges":[{"anchor":"BS1","d":1}]},
          {"type":"ranges","tag":"a","t":900.0,"ranges":[{"anchor":"BS1","d":1}]},
          {"type":"twr","tag":"a","anchor":"BS1","t":1011.0,"unit":"s","ra":0.000300020,"db":0.000300000}])";
  // Off (0) by default: every time is taken.
  EXPECT_EQ(DecodeReports(body, false, context, 1000.0).measurements.size(), 4u);
  context.limits.max_future_s = 10.0;
  context.limits.max_past_s = 60.0;
  // Receive clock 1000 s: 1011 is 11 s ahead (> 10), 900 is 100 s behind (> 60).
  const DecodeResult r = DecodeReports(body, false, context, 1000.0);
  EXPECT_EQ(r.measurements.size(), 1u);
  ASSERT_EQ(r.rejected.size(), 3u);
  EXPECT_EQ(r.rejected[0].error,
            "[1].t: more than 10 s ahead of the server clock (limits.max_future_s)");
  EXPECT_EQ(r.rejected[1].error,
            "[2].t: more than 60 s behind the server clock (limits.max_past_s)");
  EXPECT_EQ(r.rejected[2].error,
            "[3].t: more than 10 s ahead of the server clock (limits.max_future_s)");
  // Without a receive clock (0) the checks are skipped.
  EXPECT_EQ(DecodeReports(body, false, context).measurements.size(), 4u);
}

TEST(CodecLimits, RefusesABodyNestedDeeperThanTheLimitAndRejectsSuchAnNdjsonLine) {
  DecodeContext context;
  context.limits.max_depth = 8;
  // 9 levels: the array, the report, "x" holding 7 more arrays.
  const std::string deep =
      R"([{"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":1}],"x":[[[[[[[1]]]]]]]}])";
  const DecodeResult r = DecodeReports(deep, false, context);
  EXPECT_EQ(r.error, DecodeError::kTooDeep);
  EXPECT_EQ(r.message, "body: JSON nested deeper than 8 levels (limits.max_depth)");
  // One level less is within the limit (unknown keys are ignored).
  const std::string ok =
      R"([{"type":"ranges","tag":"a","t":1,"ranges":[{"anchor":"BS1","d":1}],"x":[[[[[[1]]]]]]}])";
  EXPECT_EQ(DecodeReports(ok, false, context).measurements.size(), 1u);
  // NDJSON: only the deep line is rejected.
  const std::string lines =
      "{\"type\":\"ranges\",\"tag\":\"a\",\"t\":1,\"ranges\":[{\"anchor\":\"BS1\",\"d\":1}]}\n"
      "{\"x\":[[[[[[[[[[1]]]]]]]]]]}\n";
  const DecodeResult n = DecodeReports(lines, true, context);
  ASSERT_EQ(n.error, DecodeError::kNone);
  EXPECT_EQ(n.measurements.size(), 1u);
  ASSERT_EQ(n.rejected.size(), 1u);
  EXPECT_EQ(n.rejected[0].error, "[1]: nested deeper than 8 levels");
}

TEST(CodecLimits, IdsAreOneTo64CharactersOfTheContractsSet) {
  const core::Site site = TwoAnchorSite();
  const std::string id64(64, 'a');
  const std::string id65(65, 'a');
  auto body = [](const std::string& tag) {
    return R"({"type":"ranges","tag":")" + tag + R"(","t":1,"ranges":[{"anchor":"BS1","d":1}]})";
  };
  EXPECT_EQ(Decode(body(id64), &site).measurements.size(), 1u);
  EXPECT_EQ(Decode(body("A-z_0.9:x"), &site).measurements.size(), 1u);
  for (const std::string& bad : {id65, std::string(""), std::string("a/b"),
                                 std::string("tag\\u0020x"), std::string("t\xc3\xa9")}) {
    const DecodeResult r = Decode(body(bad), &site);
    ASSERT_EQ(r.rejected.size(), 1u) << bad;
    EXPECT_EQ(r.rejected[0].error,
              "[0].tag: expected an id of 1-64 characters from [A-Za-z0-9._:-]")
        << bad;
  }
}

// The fast scanner and the DOM path must agree on every body: same accepted measurements, same
// rejections with the same messages. Each body varies one thing the scanner handles or hands on.
TEST(CodecFastPath, AgreesWithTheDomPathOnAcceptedAndRejectedReports) {
  const core::Site site = TwoAnchorSite();
  const char* reports[] = {
      R"({"type":"ranges","tag":"agv-1","t":1765600000.125,"ranges":[{"anchor":"BS1","d":12.345,"rssi":-79.5,"fp_rssi":-82.0},{"anchor":"BS2","d":40.02}]})",
      R"({"ranges":[{"d":1.5e1,"anchor":"BS3","rssi":null}],"t":17,"tag":"x","type":"ranges","note":"hi","n":3,"ok":true})",
      R"({"type":"ranges","tag":"x","t":-0,"ranges":[{"anchor":"BS1","d":-0.0}]})",
      R"({"type":"ranges","tag":"x","t":0.1000000000000000055511151231257827,"ranges":[{"anchor":"BS1","d":123456789012345678}]})",
      R"({"type":"ranges","tag":"x","t":1,"t":2,"ranges":[{"anchor":"BS1","d":1}]})",
      R"({"type":"ranges","tag":"x","t":1,"ranges":[{"anchor":"BS1","d":1},{"anchor":"BS1","d":2}]})",
      R"({"type":"ranges","tag":"x","t":1,"ranges":[{"anchor":"BS9","d":1}]})",
      R"({"type":"ranges","tag":"x","t":1,"ranges":[{"anchor":"BS1","d":01}]})",
      R"({"type":"ranges","tag":"x","t":1,"ranges":[{"anchor":"BS1","d":1.}]})",
      R"({"type":"ranges","tag":"x","t":1,"ranges":[]})",
      R"({"type":"ranges","tag":"x","t":1,"ranges":[{"anchor":"BS1"}]})",
      R"({"type":"ranges","tag":"x","t":1,"ranges":[{"anchor":"BS1","d":1,"extra":{"a":1}}]})",
      R"({"type":"ranges","tag":"x","t":"1","ranges":[{"anchor":"BS1","d":1}]})",
      R"({"type":"ranges","tag":"x","t":1,"ranges":[{"anchor":"B\u00531","d":1}]})",
      R"({"type":"twr","tag":"agv-1","anchor":"BS1","t":1.5,"unit":"dwt","ra":70001234,"db":70000000,"rb":70001234,"da":70000000})",
      R"({"type":"twr","tag":"agv-1","anchor":"BS2","t":1.5,"unit":"s","ra":0.000300020,"db":0.000300000,"rb":null,"da":null})",
      R"({"type":"twr","tag":"agv-1","anchor":"BS2","t":1.5,"unit":"s","ra":0.0001,"db":0.0002})",
      R"({"type":"twr","tag":"agv-1","anchor":"BS2","t":1.5,"unit":"ms","ra":0.0003,"db":0.0002})",
      R"({"type":"twr","tag":"agv-1","anchor":"BS2","t":1.5,"unit":"s","ra":0.0003,"db":0.0002,"rb":0.0003})",
      R"({"type":"tdoa","tag":"agv-1","t":2.0,"seq":17,"arrivals":[{"anchor":"BS1","toa":0.000123456789},{"anchor":"BS2","toa":0.000123470001}]})",
      R"({"type":"gps","tag":"x","t":1})",
      R"({})",
      R"([])",
      R"("ranges")",
  };
  std::string array = "[", ndjson;
  for (const char* r : reports) {
    if (array.size() > 1) array += ",";
    array += r;
    ndjson += std::string(r) + "\n";
  }
  array += "]";
  std::vector<std::pair<std::string, bool>> bodies = {
      {array, false}, {ndjson, true}, {ndjson, false}};
  for (const char* r : reports) bodies.push_back({r, false});
  for (const auto& [body, is_ndjson] : bodies) {
    DecodeContext fast;
    fast.site = &site;
    DecodeContext dom = fast;
    dom.fast_path = false;
    const DecodeResult a = DecodeReports(body, is_ndjson, fast);
    const DecodeResult b = DecodeReports(body, is_ndjson, dom);
    ASSERT_EQ(a.error, b.error) << body;
    EXPECT_EQ(a.message, b.message) << body;
    EXPECT_EQ(a.total, b.total) << body;
    ASSERT_EQ(a.rejected.size(), b.rejected.size()) << body;
    for (std::size_t i = 0; i < a.rejected.size(); ++i) {
      EXPECT_EQ(a.rejected[i].index, b.rejected[i].index) << body;
      EXPECT_EQ(a.rejected[i].error, b.rejected[i].error) << body;
    }
    ASSERT_EQ(a.measurements.size(), b.measurements.size()) << body;
    for (std::size_t i = 0; i < a.measurements.size(); ++i) {
      ASSERT_EQ(a.measurements[i].index(), b.measurements[i].index()) << body;
      if (const auto* x = std::get_if<core::RangeEpoch>(&a.measurements[i])) {
        const auto& y = std::get<core::RangeEpoch>(b.measurements[i]);
        EXPECT_EQ(x->tag, y.tag);
        EXPECT_EQ(x->t, y.t);  // bit for bit: the same rounding
        ASSERT_EQ(x->ranges.size(), y.ranges.size());
        for (std::size_t j = 0; j < x->ranges.size(); ++j) {
          EXPECT_EQ(x->ranges[j].anchor, y.ranges[j].anchor);
          EXPECT_EQ(x->ranges[j].d, y.ranges[j].d);
          EXPECT_EQ(std::signbit(x->ranges[j].d), std::signbit(y.ranges[j].d));
          EXPECT_EQ(x->ranges[j].rssi, y.ranges[j].rssi);
          EXPECT_EQ(x->ranges[j].fp_rssi, y.ranges[j].fp_rssi);
        }
      } else if (const auto* tx = std::get_if<core::TwrExchange>(&a.measurements[i])) {
        const auto& ty = std::get<core::TwrExchange>(b.measurements[i]);
        EXPECT_EQ(tx->tag, ty.tag);
        EXPECT_EQ(tx->anchor, ty.anchor);
        EXPECT_EQ(tx->unit, ty.unit);
        EXPECT_EQ(tx->ra, ty.ra);
        EXPECT_EQ(tx->db, ty.db);
        EXPECT_EQ(tx->rb, ty.rb);
        EXPECT_EQ(tx->da, ty.da);
      }
    }
  }
}

TEST(CodecFastPath, ReadsDecimalsBitForBitAsTheDomPathDoes) {
  // Clinger's exact path (<= 15 digits) and from_chars (longer) against nlohmann's reading (in
  // `t`, which has no upper limit).
  const char* numbers[] = {"0.1",
                           "12.345",
                           "1765600000.125",
                           "1765600000.1234",
                           "0.000123456789",
                           "999999999999999",
                           "9999999999999999",
                           "0.30000000000000004",
                           "123456.7890123456789",
                           "1e-5",
                           "2.5E+3",
                           "-0.0",
                           "0",
                           "7"};
  for (const char* n : numbers) {
    const std::string body =
        std::string(R"({"type":"ranges","tag":"x","ranges":[{"anchor":"BS1","d":1}],"t":)") + n +
        "}";
    const DecodeResult r = Decode(body);
    ASSERT_EQ(r.measurements.size(), 1u) << n;
    const double got = std::get<core::RangeEpoch>(r.measurements[0]).t;
    const double want = nlohmann::json::parse(n).get<double>();
    EXPECT_EQ(got, want) << n;
    EXPECT_EQ(std::signbit(got), std::signbit(want)) << n;
  }
}

TEST(Codec, WritesTheIngestReplyAndErrorsAsTheContractShowsThem) {
  const auto reply = nlohmann::json::parse(IngestReplyJson(3, {{1, "[1].t: missing"}}));
  EXPECT_EQ(reply.at("accepted"), 3);
  EXPECT_EQ(reply.at("rejected").at(0).at("index"), 1);
  EXPECT_EQ(reply.at("rejected").at(0).at("error"), "[1].t: missing");
  const auto error = nlohmann::json::parse(ErrorJson("body: \"x\"", "invalid_json"));
  EXPECT_EQ(error.at("error"), "body: \"x\"");
  EXPECT_EQ(error.at("code"), "invalid_json");
}

TEST(Codec, WritesZoneStatsWithTheContractsKeys) {
  core::ZoneStats s;
  s.predicted_rmse = 0.035;
  s.measured.n = 3;
  s.measured.within = {{0.08, 0.97}, {0.15, 1.0}};
  s.fixes_per_s = 40.2;
  const auto j = nlohmann::json::parse(ZoneStatsJson(s));
  EXPECT_DOUBLE_EQ(j.at("predicted").at("rmse").get<double>(), 0.035);
  EXPECT_EQ(j.at("measured").at("n"), 3);
  EXPECT_DOUBLE_EQ(j.at("measured").at("within").at("0.08").get<double>(), 0.97);
  EXPECT_DOUBLE_EQ(j.at("measured").at("within").at("0.15").get<double>(), 1.0);
  EXPECT_DOUBLE_EQ(j.at("live").at("fixes_per_s").get<double>(), 40.2);
  EXPECT_TRUE(j.at("live").contains("outlier_share"));
}

TEST(Codec, WritesAnItemWithNullShelfAndZoneWhenNone) {
  core::ItemEstimate item;
  item.pos = core::Vec3(1, 2, 0.5);
  item.sigma = 0.02;
  item.since = 10;
  const auto j = nlohmann::json::parse(ItemJson(item));
  EXPECT_EQ(j.at("pos").size(), 3u);
  EXPECT_TRUE(j.at("shelf").is_null());
  EXPECT_TRUE(j.at("zone").is_null());
  EXPECT_TRUE(j.at("level").is_null());
}

TEST(Codec, WritesAnItemsStateAndLevel) {
  core::ItemEstimate item;
  item.state = "moving";
  item.level = 2;
  item.shelf = "R01";
  const auto j = nlohmann::json::parse(ItemJson(item));
  EXPECT_EQ(j.at("state"), "moving");
  EXPECT_EQ(j.at("level"), 2);
  EXPECT_EQ(j.at("shelf"), "R01");
}

}  // namespace
}  // namespace rtls::server
