#include "db/track_chunk.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include "core/fix_json.h"
#include "db/error.h"
#include "db_test_util.h"

namespace rtls::db::chunk {
namespace {

using testing::ExpectSameFix;
using testing::SampleFix;

constexpr double kT0 = 1765600000.125;

TEST(FixJsonParse, ReadsBackEveryFieldTheTextCarries) {
  for (int i = 0; i < 12; ++i) {
    const core::Fix f = SampleFix("agv-1", kT0 + 0.1 * i, i);
    core::Fix back;
    ASSERT_TRUE(ParseFixJson(core::FixToJson(f), &back)) << core::FixToJson(f);
    ExpectSameFix(back, f);
    EXPECT_EQ(back.cov(2, 2), 0.0);  // the text has the horizontal part only
  }
}

TEST(FixJsonParse, UndoesTheEscapesOfNamesAndReadsNullAsNan) {
  core::Fix f = SampleFix("tag \"q\" \\ \n\t\x01", kT0, 1);
  f.zone = "Z\r1";
  f.rejected = {"a\"b", ""};
  f.residual = std::numeric_limits<double>::quiet_NaN();
  core::Fix back;
  ASSERT_TRUE(ParseFixJson(core::FixToJson(f), &back)) << core::FixToJson(f);
  EXPECT_EQ(back.tag, f.tag);
  EXPECT_EQ(back.zone, f.zone);
  EXPECT_EQ(back.rejected, f.rejected);
  EXPECT_TRUE(std::isnan(back.residual));
}

TEST(FixJsonParse, RefusesEveryTruncationAndTrailingBytes) {
  const std::string text = core::FixToJson(SampleFix("agv-1", kT0, 3));
  core::Fix back;
  for (std::size_t n = 0; n < text.size(); ++n) {
    EXPECT_FALSE(ParseFixJson(text.substr(0, n), &back)) << n;
  }
  EXPECT_FALSE(ParseFixJson(text + " ", &back));
  std::string other_source = text;
  other_source.replace(other_source.find("\"source\":\"") + 10, 3, "xyz");
  EXPECT_FALSE(ParseFixJson(other_source, &back));
}

TEST(FixRecord, RoundTripsAndRefusesEveryTruncation) {
  std::string bytes;
  for (int i = 0; i < 5; ++i)
    AppendRecord(SampleFix("item-" + std::to_string(i), kT0 + i, i), &bytes);
  std::string_view in(bytes);
  for (int i = 0; i < 5; ++i) {
    core::Fix f;
    ASSERT_TRUE(ReadRecord(&in, &f));
    ExpectSameFix(f, SampleFix("item-" + std::to_string(i), kT0 + i, i));
  }
  EXPECT_TRUE(in.empty());
  std::string one;
  AppendRecord(SampleFix("agv-1", kT0, 3), &one);
  for (std::size_t n = 0; n < one.size(); ++n) {
    std::string_view cut(one.data(), n);
    core::Fix f;
    EXPECT_FALSE(ReadRecord(&cut, &f)) << n;
  }
}

TEST(FixRecord, ANameTooLongForItsLengthFieldIsAnError) {
  core::Fix f = SampleFix("a", kT0);
  f.zone = std::string(300, 'z');
  std::string out;
  EXPECT_THROW(AppendRecord(f, &out), DbError);
}

TEST(Chunk, IndexesItsTextsByTimeAndFindsTheFirstAtOrAfter) {
  Builder b;
  for (int i = 0; i < 6; ++i) b.Add(kT0 + i, core::FixToJson(SampleFix("a", kT0 + i, i)));
  // (times kT0 + i, texts of SampleFix i)
  const std::string bytes(b.Finish());
  View v;
  ASSERT_TRUE(v.Parse(bytes));
  ASSERT_EQ(v.size(), 6u);
  for (int i = 0; i < 6; ++i) {
    const auto k = static_cast<std::size_t>(i);
    EXPECT_EQ(v.t(k), kT0 + i);
    EXPECT_EQ(v.text(k), core::FixToJson(SampleFix("a", kT0 + i, i)));
  }
  EXPECT_EQ(v.LowerBound(kT0 - 1), 0u);
  EXPECT_EQ(v.LowerBound(kT0 + 2), 2u);
  EXPECT_EQ(v.LowerBound(kT0 + 2.5), 3u);
  EXPECT_EQ(v.LowerBound(kT0 + 9), 6u);
}

TEST(Chunk, RefusesShortOrDisorderedBytes) {
  Builder b;
  b.Add(kT0, "{}");
  b.Add(kT0 + 1, "{}");
  const std::string bytes(b.Finish());
  View v;
  for (std::size_t n = 0; n + 4 < bytes.size(); ++n) {  // any cut into the header or index
    EXPECT_FALSE(v.Parse(bytes.substr(0, n))) << n;
  }
  std::string swapped = bytes;  // second time made earlier than the first
  const double earlier = kT0 - 1;
  std::memcpy(&swapped[5 + 12], &earlier, 8);
  EXPECT_FALSE(v.Parse(swapped));
  std::string format = bytes;
  format[0] = 9;
  EXPECT_FALSE(v.Parse(format));
}

}  // namespace
}  // namespace rtls::db::chunk
