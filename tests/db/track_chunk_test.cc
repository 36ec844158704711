#include "db/track_chunk.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <optional>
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
    // The text has the horizontal part and sigma_z (v1.1): zz comes back to its last bit or so.
    EXPECT_NEAR(back.cov(2, 2), f.cov(2, 2), 1e-15 * f.cov(2, 2));
    EXPECT_EQ(back.cov(0, 2), 0.0);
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

// v1.1 sigma_z: a fix solved in 3D keeps its z variance through the record (exactly) and the text
// (as sigma_z); one at a known height (zz 0) has neither, and a record written before v1.1
// (flags 0 or 1) reads as before.
TEST(FixRecord, AFixSolvedIn3DKeepsItsHeightSigmaThroughRecordAndText) {
  core::Fix f = SampleFix("agv-1", kT0, 2);
  f.cov(2, 2) = 0.0625;
  std::string bytes;
  AppendRecord(f, &bytes);
  std::string_view in(bytes);
  core::Fix back;
  ASSERT_TRUE(ReadRecord(&in, &back));
  EXPECT_EQ(back.cov(2, 2), 0.0625);
  const std::string text = core::FixToJson(back);
  EXPECT_NE(text.find(R"("sigma_z":0.25,)"), std::string::npos) << text;
  core::Fix parsed;
  ASSERT_TRUE(ParseFixJson(text, &parsed));
  EXPECT_EQ(parsed.cov(2, 2), 0.0625);
  EXPECT_EQ(core::FixToJson(parsed), text);
  f.cov(2, 2) = 0.0;
  std::string flat;
  AppendRecord(f, &flat);
  EXPECT_EQ(flat.size() + 8, bytes.size());  // no z variance stored
  std::string_view fin(flat);
  ASSERT_TRUE(ReadRecord(&fin, &back));
  EXPECT_EQ(back.cov(2, 2), 0.0);
  EXPECT_EQ(core::FixToJson(back).find("sigma_z"), std::string::npos);
  EXPECT_FALSE(ParseFixJson(R"({"tag":"a","t":1,"x":0,"y":0,"z":0,"sigma_z":-1,"cov":[1,0,1],)"
                            R"("zone":null,"anchors":0,"rejected":[],"residual":0,)"
                            R"("source":"ranges","filtered":false})",
                            &parsed));
}

// An item's fix carries its state and level (docs/items.md) through the record and the text; a
// state that is none of the three, or a negative level, is refused by both readers.
TEST(FixRecord, AnItemsStateAndLevelRoundTripThroughRecordAndText) {
  for (const char* state : {"settling", "at_rest", "moving"}) {
    for (const std::optional<int> level : {std::optional<int>(), std::optional<int>(0),
                                           std::optional<int>(3), std::optional<int>(255)}) {
      core::Fix f = SampleFix("pallet-1", kT0, 2);
      f.item_state = state;
      f.item_level = level;
      std::string bytes;
      AppendRecord(f, &bytes);
      std::string_view in(bytes);
      core::Fix back;
      ASSERT_TRUE(ReadRecord(&in, &back));
      EXPECT_TRUE(in.empty());
      ExpectSameFix(back, f);
      const std::string text = core::FixToJson(back);
      const std::string want = std::string(R"(,"item":{"state":")") + state + R"(","level":)" +
                               (level ? std::to_string(*level) : "null") + "}}";
      ASSERT_GE(text.size(), want.size());
      EXPECT_EQ(text.substr(text.size() - want.size()), want) << text;
      core::Fix parsed;
      ASSERT_TRUE(ParseFixJson(text, &parsed)) << text;
      ExpectSameFix(parsed, f);
      for (std::size_t n = 0; n < bytes.size(); ++n) {
        std::string_view cut(bytes.data(), n);
        EXPECT_FALSE(ReadRecord(&cut, &back)) << n;
      }
    }
  }
  // A fix of a tag that is not an item has no `item` member, and a parsed one clears it.
  core::Fix plain = SampleFix("agv-1", kT0, 2);
  EXPECT_EQ(core::FixToJson(plain).find("item"), std::string::npos);
  core::Fix reused = SampleFix("pallet-1", kT0, 1);
  ASSERT_FALSE(reused.item_state.empty());
  ASSERT_TRUE(ParseFixJson(core::FixToJson(plain), &reused));
  EXPECT_TRUE(reused.item_state.empty());
  EXPECT_FALSE(reused.item_level.has_value());
  // Refused: another state, a negative or fractional level, a missing level.
  const std::string good = core::FixToJson(SampleFix("pallet-1", kT0, 1));
  const std::size_t at = good.find(R"("item":)");
  ASSERT_NE(at, std::string::npos) << good;
  core::Fix parsed;
  for (const char* item :
       {R"("item":{"state":"flying","level":1}})", R"("item":{"state":"","level":1}})",
        R"("item":{"state":"moving","level":-1}})", R"("item":{"state":"moving","level":1.5}})",
        R"("item":{"state":"moving"}})"}) {
    EXPECT_FALSE(ParseFixJson(good.substr(0, at) + item, &parsed)) << item;
  }
  core::Fix bad = SampleFix("pallet-1", kT0, 1);
  bad.item_state = "flying";
  std::string out;
  EXPECT_THROW(AppendRecord(bad, &out), DbError);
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

TEST(Chunk, CompressesItsTextsAndRefusesADamagedBlock) {
  Builder b;
  for (int i = 0; i < 32; ++i) b.Add(kT0 + i, core::FixToJson(SampleFix("agv-1", kT0 + i, i)));
  const std::string plain(b.Finish(/*compress=*/false));
  const std::string packed(b.Finish());
  EXPECT_EQ(plain[0], static_cast<char>(kFormatPlain));
  EXPECT_EQ(packed[0], static_cast<char>(kFormatLz4));
  EXPECT_LT(packed.size() * 3, plain.size() * 2) << packed.size() << " vs " << plain.size();
  View a, c;
  ASSERT_TRUE(a.Parse(plain));
  ASSERT_TRUE(c.Parse(packed));
  ASSERT_EQ(a.size(), c.size());
  for (std::size_t i = 0; i < a.size(); ++i) EXPECT_EQ(a.text(i), c.text(i));
  // A changed byte in the compressed block, a cut one, a stated size that does not match.
  const std::size_t block = 5 + 32 * 12 + 4;
  std::string cut = packed.substr(0, packed.size() - 3);
  EXPECT_FALSE(c.Parse(cut));
  std::string size = packed;
  size[block - 4] ^= 1;
  EXPECT_FALSE(c.Parse(size));
  int refused = 0;
  for (std::size_t i = block; i < packed.size(); i += 7) {
    std::string bad = packed;
    bad[i] = static_cast<char>(bad[i] ^ 0x5a);
    View v;
    // LZ4 carries no checksum: a flipped literal byte still decompresses (to a different text);
    // a flipped token or offset mostly does not. Either way nothing reads out of bounds.
    if (!v.Parse(bad)) ++refused;
  }
  EXPECT_GT(refused, 0);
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
