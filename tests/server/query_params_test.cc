// Query parameters of track and export: each violation names its parameter.
#include "server/query_params.h"

#include <gtest/gtest.h>

#include <string>

namespace rtls::server {
namespace {

TEST(QueryParams, FiniteNumbersArePlainDecimals) {
  double d = 0.0;
  EXPECT_TRUE(ParseFiniteNumber("1765600000.125", &d));
  EXPECT_DOUBLE_EQ(d, 1765600000.125);
  EXPECT_TRUE(ParseFiniteNumber("-3.5e2", &d));
  EXPECT_DOUBLE_EQ(d, -350.0);
  EXPECT_TRUE(ParseFiniteNumber("1.7e+9", &d));  // JavaScript's String(1.7e9) style exponent
  EXPECT_DOUBLE_EQ(d, 1.7e9);
  for (const char* bad : {"", " 1", "1 ", "+1", "inf", "-inf", "nan", "NaN", "1e999", "0x10", "1,5",
                          "1.5e", "--1", "1-", "."}) {
    EXPECT_FALSE(ParseFiniteNumber(bad, &d)) << bad;
  }
}

TEST(QueryParams, BoundedIntegersAreDigitsOnlyWithinTheRange) {
  long n = 0;
  EXPECT_TRUE(ParseBoundedInt("100000", 1, 100000, &n));
  EXPECT_EQ(n, 100000);
  for (const char* bad :
       {"", "0", "100001", "-1", "+5", " 5", "5 ", "1e3", "5.0", "99999999999999999999"}) {
    EXPECT_FALSE(ParseBoundedInt(bad, 1, 100000, &n)) << bad;
  }
}

TEST(QueryParams, TagListsAreValidIdsWithinTheCount) {
  std::vector<std::string> tags;
  std::string why;
  ASSERT_TRUE(ParseTagList("agv-1,pallet.2:x", 3, &tags, &why)) << why;
  EXPECT_EQ(tags, (std::vector<std::string>{"agv-1", "pallet.2:x"}));
  EXPECT_FALSE(ParseTagList("a,,b", 3, &tags, &why));
  EXPECT_NE(why.find("empty tag id at position 2"), std::string::npos) << why;
  EXPECT_FALSE(ParseTagList("", 3, &tags, &why));
  EXPECT_FALSE(ParseTagList("a b", 3, &tags, &why));
  EXPECT_NE(why.find("\"a b\""), std::string::npos) << why;
  EXPECT_FALSE(ParseTagList(std::string(65, 'x'), 3, &tags, &why));
  EXPECT_FALSE(ParseTagList("a,b,c,d", 3, &tags, &why));
  EXPECT_NE(why.find("more than 3"), std::string::npos) << why;
  EXPECT_TRUE(ParseTagList("a,b,c", 3, &tags, &why));
}

TEST(QueryParams, TrackQueryHasDefaultsAndNamesEachViolation) {
  TrackQuery q;
  QueryError e;
  ASSERT_TRUE(ParseTrackQuery({}, &q, &e));
  EXPECT_EQ(q.limit, kDefaultTrackLimit);
  EXPECT_LT(q.from, q.to);
  ASSERT_TRUE(
      ParseTrackQuery({{"from", "10"}, {"to", "20.5"}, {"limit", "7"}, {"_", "123"}}, &q, &e))
      << e.message;
  EXPECT_DOUBLE_EQ(q.from, 10.0);
  EXPECT_DOUBLE_EQ(q.to, 20.5);
  EXPECT_EQ(q.limit, 7);

  const std::vector<std::pair<QueryParams, std::string>> bad = {
      {{{"from", "abc"}}, "from"},
      {{{"to", "inf"}}, "to"},
      {{{"from", "5"}, {"to", "4"}}, "from"},
      {{{"limit", "0"}}, "limit"},
      {{{"limit", "100001"}}, "limit"},
      {{{"limit", "ten"}}, "limit"},
      {{{"limit", "5"}, {"limit", "6"}}, "limit"},
      {{{"limt", "5"}}, "limt"},
  };
  for (const auto& [params, param] : bad) {
    EXPECT_FALSE(ParseTrackQuery(params, &q, &e)) << param;
    EXPECT_EQ(e.param, param);
    EXPECT_EQ(e.message.rfind(param + ": ", 0), 0u) << e.message;
    EXPECT_NE(e.Json().find("\"code\":\"bad_parameter\""), std::string::npos) << e.Json();
  }
}

TEST(QueryParams, ExportQueryChecksFormatTagsAndSmoothed) {
  ExportQuery q;
  QueryError e;
  ASSERT_TRUE(ParseExportQuery({{"tags", "a,b"}, {"format", "csv"}, {"smoothed", "1"}}, &q, &e))
      << e.message;
  EXPECT_EQ(q.format, db::ExportFormat::kCsv);
  EXPECT_EQ(q.tags.size(), 2u);
  EXPECT_TRUE(q.smoothed);
  ASSERT_TRUE(ParseExportQuery({}, &q, &e));
  EXPECT_EQ(q.format, db::ExportFormat::kNdjson);
  EXPECT_TRUE(q.tags.empty());
  EXPECT_FALSE(q.smoothed);

  std::string many;
  for (std::size_t i = 0; i <= kMaxExportTags; ++i) many += (i ? ",t" : "t") + std::to_string(i);
  const std::vector<std::pair<QueryParams, std::string>> bad = {
      {{{"format", "xml"}}, "format"},     {{{"format", "CSV"}}, "format"},
      {{{"tags", "ok,no way"}}, "tags"},   {{{"tags", many}}, "tags"},
      {{{"smoothed", "yes"}}, "smoothed"}, {{{"from", "1e400"}}, "from"},
      {{{"limit", "5"}}, "limit"},  // not an export parameter
  };
  for (const auto& [params, param] : bad) {
    EXPECT_FALSE(ParseExportQuery(params, &q, &e)) << param;
    EXPECT_EQ(e.param, param) << e.message;
  }
}

TEST(QueryParams, AccuracyGridQueryDefaultsItsStepByZoneAndNamesEachViolation) {
  AccuracyGridQuery q;
  QueryError e;
  ASSERT_TRUE(ParseAccuracyGridQuery({}, &q, &e));
  EXPECT_EQ(q.zone, "");
  EXPECT_EQ(q.step, 0.5);
  ASSERT_TRUE(ParseAccuracyGridQuery({{"zone", "Z1"}}, &q, &e));  // the engine's own 1 m step
  EXPECT_EQ(q.zone, "Z1");
  EXPECT_EQ(q.step, 1.0);
  ASSERT_TRUE(ParseAccuracyGridQuery({{"step", "0.25"}, {"_", "1"}}, &q, &e)) << e.message;
  EXPECT_EQ(q.step, 0.25);

  const std::vector<std::pair<QueryParams, std::string>> bad = {
      {{{"step", "abc"}}, "step"},    {{{"step", "0.01"}}, "step"},
      {{{"step", "11"}}, "step"},     {{{"step", "1"}, {"step", "2"}}, "step"},
      {{{"zone", "no way"}}, "zone"}, {{{"bogus", "1"}}, "bogus"},
  };
  for (const auto& [params, param] : bad) {
    EXPECT_FALSE(ParseAccuracyGridQuery(params, &q, &e)) << param;
    EXPECT_EQ(e.param, param) << e.message;
  }
}

TEST(QueryParams, ErrorJsonEscapesWhatTheClientSent) {
  ExportQuery q;
  QueryError e;
  ASSERT_FALSE(ParseExportQuery({{"x\"\n\x01y", "1"}}, &q, &e));
  const std::string json = e.Json();
  EXPECT_EQ(json.find('\n'), std::string::npos) << json;
  EXPECT_EQ(json.find('\x01'), std::string::npos) << json;
}

TEST(QueryParams, SplitsAndDecodesARawQueryString) {
  const QueryParams p = SplitQueryString("tags=a%2Cb&from=1&&flag&to=2+3&bad=%zz%4");
  ASSERT_EQ(p.size(), 5u);
  EXPECT_EQ(p[0], (std::pair<std::string, std::string>{"tags", "a,b"}));
  EXPECT_EQ(p[1].second, "1");
  EXPECT_EQ(p[2], (std::pair<std::string, std::string>{"flag", ""}));
  EXPECT_EQ(p[3].second, "2 3");
  EXPECT_EQ(p[4].second, "%zz%4");
}

}  // namespace
}  // namespace rtls::server
