#include "db/sqlite_track_store.h"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <filesystem>
#include <limits>
#include <thread>

#include "core/fix_json.h"
#include "db/sqlite.h"
#include "db/track_json.h"
#include "db_test_util.h"

namespace rtls::db {
namespace {

using sqlite::Connection;
using testing::ExpectSameFix;
using testing::SampleFix;
using testing::TempDir;

constexpr double kT0 = 1765600000.125;

WriteBatch Batch(std::vector<core::Fix> fixes, double recv_t = kT0 + 1.0) {
  WriteBatch b;
  b.fixes = std::move(fixes);
  b.recv_t = recv_t;
  return b;
}

// One fix at `t` for each of tags "tag-0" .. "tag-<n-1>" (value i), as one batch.
WriteBatch TagsAt(int n, double t, int i) {
  std::vector<core::Fix> fixes;
  for (int tag = 0; tag < n; ++tag) fixes.push_back(SampleFix("tag-" + std::to_string(tag), t, i));
  return Batch(std::move(fixes));
}

TEST(SqliteTrackStore, EveryFieldOfAFixRoundTrips) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  std::vector<core::Fix> fixes;
  for (int i = 0; i < 12; ++i) fixes.push_back(SampleFix("agv-1", kT0 + 0.1 * i, i));
  store.Write(Batch(fixes));
  const TrackPage page = store.Track("agv-1", kT0, kT0 + 100, 100);
  ASSERT_EQ(page.points.size(), fixes.size());
  for (std::size_t i = 0; i < fixes.size(); ++i) ExpectSameFix(page.points[i], fixes[i]);
  EXPECT_FALSE(page.next.has_value());
}

TEST(SqliteTrackStore, TimeKeepsItsMicrosecondsOnUnixEpochSeconds) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  // 1.7e9 s with 1e-6 s steps: doubles hold ~2.4e-7 s there, the REAL column keeps all 64 bits.
  store.Write(Batch({SampleFix("a", 1765600000.000001), SampleFix("a", 1765600000.000002)}));
  const TrackPage page = store.Track("a", 0, 2e9, 10);
  ASSERT_EQ(page.points.size(), 2u);
  EXPECT_EQ(page.points[0].t, 1765600000.000001);
  EXPECT_EQ(page.points[1].t, 1765600000.000002);
}

TEST(SqliteTrackStore, NanValuesReadBackAsNanInsteadOfFailingTheBatch) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  core::Fix f = SampleFix("a", kT0);
  f.residual = std::numeric_limits<double>::quiet_NaN();
  f.cov(1, 1) = std::numeric_limits<double>::infinity();
  store.Write(Batch({f}));
  for (const bool sealed : {false, true}) {  // from the tail's record, then from the chunk's text
    if (sealed) store.SealAll();
    const TrackPage page = store.Track("a", 0, 2e9, 10);
    ASSERT_EQ(page.points.size(), 1u);
    EXPECT_TRUE(std::isnan(page.points[0].residual)) << sealed;
    EXPECT_TRUE(std::isnan(page.points[0].cov(1, 1))) << sealed;  // JSON null: not a number
    EXPECT_EQ(page.points[0].pos, f.pos);
  }
}

TEST(SqliteTrackStore, PagesCoverTheRangeExactlyOnceInTimeOrder) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  std::vector<core::Fix> fixes;
  // Written out of order, and with another tag in between, to show ordering and filtering.
  for (int i = 99; i >= 0; --i) {
    fixes.push_back(SampleFix("agv-1", kT0 + 0.1 * i, i));
    fixes.push_back(SampleFix("agv-2", kT0 + 0.1 * i, i));
  }
  store.Write(Batch(fixes));
  // [kT0 + 1.0, kT0 + 8.95] holds i = 10..89: 80 points, pages of 30 -> 30, 30, 20.
  const double from = kT0 + 0.1 * 10, to = kT0 + 8.95;
  std::vector<double> seen;
  double cursor = from;
  int pages = 0;
  for (;;) {
    const TrackPage page = store.Track("agv-1", cursor, to, 30);
    ++pages;
    for (const core::Fix& f : page.points) {
      EXPECT_EQ(f.tag, "agv-1");
      seen.push_back(f.t);
    }
    if (!page.next) break;
    EXPECT_GT(*page.next, page.points.back().t);
    cursor = *page.next;
    ASSERT_LT(pages, 10);
  }
  EXPECT_EQ(pages, 3);
  ASSERT_EQ(seen.size(), 80u);
  for (int k = 0; k < 80; ++k) EXPECT_EQ(seen[k], kT0 + 0.1 * (k + 10));
}

// With small chunks (the fixes sealed into several chunks, the replacements merged into them) and
// with chunks larger than the track (everything still in the log and the in-memory tail).
class TrackJsonAnswer : public ::testing::TestWithParam<bool> {};

TEST_P(TrackJsonAnswer, IsTheEncodingOfTrackPageForPageAndSurvivesAReplace) {
  TempDir dir;
  SqliteOptions options;
  options.chunk_fixes = GetParam() ? 8 : 1000;
  SqliteTrackStore store(dir.File("t.db"), options);
  std::vector<core::Fix> fixes;
  for (int i = 0; i < 70; ++i) fixes.push_back(SampleFix("agv-1", kT0 + 0.1 * i, i));
  fixes.push_back(SampleFix("agv-2", kT0, 1));
  store.Write(Batch(fixes));
  // A later fix of the same time replaces the earlier one and so its stored text: once while the
  // chunk is sealed (the fix joins it), once into a sealed chunk (a late fix merged into it).
  store.Write(Batch({SampleFix("agv-1", kT0 + 0.5, 41)}));
  store.Write(Batch({SampleFix("agv-1", kT0 + 0.5, 42)}));
  if (GetParam()) store.SealAll();
  store.Write(Batch({SampleFix("agv-1", kT0 + 0.3, 43)}));
  double cursor = kT0;
  int pages = 0;
  std::size_t total = 0;
  for (;;) {
    const TrackPage page = store.Track("agv-1", cursor, kT0 + 100, 25);
    std::string expected = "{\"tag\":\"agv-1\",\"points\":[";
    for (std::size_t i = 0; i < page.points.size(); ++i) {
      if (i > 0) expected += ",";
      expected += core::FixToJson(page.points[i]);
    }
    std::string got = "{\"tag\":\"agv-1\",\"points\":[";
    const TrackJsonPage text_page = store.AppendTrackPoints("agv-1", cursor, kT0 + 100, 25, &got);
    EXPECT_EQ(got, expected);
    EXPECT_EQ(text_page.points, page.points.size());
    EXPECT_EQ(text_page.next, page.next);
    total += page.points.size();
    ++pages;
    if (!page.next) break;
    cursor = *page.next;
    ASSERT_LT(pages, 10);
  }
  EXPECT_EQ(pages, 3);
  EXPECT_EQ(total, 70u);
  EXPECT_EQ(store.Track("agv-1", kT0 + 0.5, kT0 + 0.5, 1).points.at(0).anchors,
            SampleFix("agv-1", kT0 + 0.5, 42).anchors);
  ExpectSameFix(store.Track("agv-1", kT0 + 0.3, kT0 + 0.3, 1).points.at(0),
                SampleFix("agv-1", kT0 + 0.3, 43), /*full_cov=*/false);
  EXPECT_EQ(store.CountFixes(), 71);
  std::string one;
  store.AppendTrackPoints("agv-1", kT0 + 0.5, kT0 + 0.5, 1, &one);
  EXPECT_EQ(one, core::FixToJson(SampleFix("agv-1", kT0 + 0.5, 42)));
  std::string none;
  const TrackJsonPage empty = store.AppendTrackPoints("nobody", 0, 2e9, 10, &none);
  EXPECT_EQ(none, "");
  EXPECT_EQ(empty.points, 0u);
  EXPECT_FALSE(empty.next.has_value());
}

INSTANTIATE_TEST_SUITE_P(SqliteTrackStore, TrackJsonAnswer, ::testing::Bool(),
                         [](const ::testing::TestParamInfo<bool>& p) {
                           return p.param ? "SealedChunks" : "OpenTail";
                         });

TEST(SqliteTrackStore, APageThatEndsExactlyAtTheRangesEndHasNoNext) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  store.Write(Batch({SampleFix("a", kT0), SampleFix("a", kT0 + 1), SampleFix("a", kT0 + 2)}));
  EXPECT_FALSE(store.Track("a", kT0, kT0 + 2, 3).next.has_value());
  const TrackPage page = store.Track("a", kT0, kT0 + 2, 2);
  ASSERT_TRUE(page.next.has_value());
  EXPECT_EQ(*page.next, kT0 + 2);
}

TEST(SqliteTrackStore, ALaterFixOfTheSameTimeReplacesTheEarlierOne) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  core::Fix raw = SampleFix("a", kT0, 1);
  raw.filtered = false;
  core::Fix filtered = raw;
  filtered.filtered = true;
  filtered.pos.x() += 0.5;
  store.Write(Batch({raw}));
  store.Write(Batch({filtered}));
  // And twice in one batch: the last one wins there too.
  core::Fix again = filtered;
  again.residual = 0.5;
  store.Write(Batch({filtered, again}));
  const TrackPage page = store.Track("a", 0, 2e9, 10);
  ASSERT_EQ(page.points.size(), 1u);
  ExpectSameFix(page.points[0], again);
  EXPECT_EQ(store.CountFixes(), 1);
}

TEST(SqliteTrackStore, TagsAreCreatedFromFixesAndKeepTheirFirstAndLastTime) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  store.Write(Batch({SampleFix("b", kT0 + 5), SampleFix("a", kT0 + 2), SampleFix("b", kT0 + 3)}));
  WriteBatch kinds;
  kinds.tags.push_back(TagRecord{"b", "agv", 0, 0});
  kinds.fixes.push_back(SampleFix("b", kT0 + 1));  // earlier than any: widens first_seen
  store.Write(kinds);
  const std::vector<TagRecord> tags = store.Tags();
  ASSERT_EQ(tags.size(), 2u);
  EXPECT_EQ(tags[0].id, "a");
  EXPECT_EQ(tags[0].kind, "unknown");
  EXPECT_EQ(tags[0].first_seen, kT0 + 2);
  EXPECT_EQ(tags[0].last_seen, kT0 + 2);
  EXPECT_EQ(tags[1].id, "b");
  EXPECT_EQ(tags[1].kind, "agv");
  EXPECT_EQ(tags[1].first_seen, kT0 + 1);
  EXPECT_EQ(tags[1].last_seen, kT0 + 5);
  ASSERT_TRUE(store.Tag("b").has_value());
  EXPECT_EQ(store.Tag("b")->kind, "agv");
  EXPECT_FALSE(store.Tag("nobody").has_value());
}

TEST(SqliteTrackStore, ItemsAreReplacedByTheirLatestEstimate) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  WriteBatch b;
  b.items.push_back(
      ItemRecord{"pallet-1", core::Vec3(1, 2, 0.5), 0.04, kT0, "R01", "Z1", kT0, "settling", 0});
  b.items.push_back(ItemRecord{"pallet-2", core::Vec3(3, 4, 0.5), 0.05, kT0, "", "", kT0, "at_rest",
                               std::nullopt});
  store.Write(b);
  WriteBatch update;
  update.items.push_back(ItemRecord{"pallet-1", core::Vec3(1.1, 2, 0.5), 0.03, kT0 + 9, "R02", "",
                                    kT0 + 10, "moving", 3});
  store.Write(update);
  const std::vector<ItemRecord> items = store.Items();
  ASSERT_EQ(items.size(), 2u);
  EXPECT_EQ(items[0].tag, "pallet-1");
  EXPECT_EQ(items[0].pos, core::Vec3(1.1, 2, 0.5));
  EXPECT_EQ(items[0].sigma, 0.03);
  EXPECT_EQ(items[0].since, kT0 + 9);
  EXPECT_EQ(items[0].shelf, "R02");
  EXPECT_EQ(items[0].zone, "");
  EXPECT_EQ(items[0].updated, kT0 + 10);
  EXPECT_EQ(items[0].state, "moving");
  EXPECT_EQ(items[0].level, 3);
  EXPECT_EQ(items[1].shelf, "");
  EXPECT_EQ(items[1].state, "at_rest");
  EXPECT_FALSE(items[1].level.has_value());
  ASSERT_TRUE(store.Item("pallet-2").has_value());
  EXPECT_EQ(store.Item("pallet-2")->sigma, 0.05);
  EXPECT_FALSE(store.Item("pallet-3").has_value());
}

TEST(SqliteTrackStore, LatestFixesGiveTheNewestFixOfEveryTagForRestartRecovery) {
  TempDir dir;
  const std::string path = dir.File("t.db");
  {
    SqliteTrackStore store(path);
    store.Write(Batch({SampleFix("a", kT0 + 1, 1), SampleFix("a", kT0 + 3, 3),
                       SampleFix("a", kT0 + 2, 2), SampleFix("b", kT0 + 7, 7)}));
  }
  SqliteTrackStore reopened(path);
  const std::vector<core::Fix> latest = reopened.LatestFixes();
  ASSERT_EQ(latest.size(), 2u);
  ExpectSameFix(latest[0], SampleFix("a", kT0 + 3, 3));
  ExpectSameFix(latest[1], SampleFix("b", kT0 + 7, 7));
}

TEST(SqliteTrackStore, DeleteOlderThanRemovesOnlyOldFixesInBoundedChunks) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  std::vector<core::Fix> fixes;
  for (int i = 0; i < 50; ++i) {
    fixes.push_back(SampleFix("a", kT0 + i));
    fixes.push_back(SampleFix("b", kT0 + i));
  }
  WriteBatch b = Batch(fixes);
  b.raw.push_back(RawReport{kT0 + 10, "a", kT0 + 10, "ranges", "{}"});
  store.Write(b);
  // Cutoff kT0 + 20: t = kT0 .. kT0 + 19 of both tags are old, 40 rows (and the raw report).
  EXPECT_EQ(store.DeleteOlderThan(kT0 + 20, 15), 15);
  EXPECT_EQ(store.DeleteOlderThan(kT0 + 20, 15), 15);
  EXPECT_EQ(store.DeleteOlderThan(kT0 + 20, 15), 11);  // 10 fixes + 1 raw report
  EXPECT_EQ(store.DeleteOlderThan(kT0 + 20, 15), 0);
  EXPECT_EQ(store.CountFixes(), 60);
  EXPECT_EQ(store.Track("a", 0, 2e9, 1000).points.front().t, kT0 + 20);
  EXPECT_EQ(store.Track("b", 0, 2e9, 1000).points.front().t, kT0 + 20);
}

TEST(SqliteTrackStore, ScanVisitsTheChosenTagsByTagThenTimeAndStopsWhenAsked) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  store.Write(Batch({SampleFix("c", kT0 + 1), SampleFix("a", kT0 + 2), SampleFix("a", kT0 + 1),
                     SampleFix("b", kT0 + 1), SampleFix("c", kT0 + 0.5)}));
  std::vector<std::pair<std::string, double>> seen;
  const auto collect = [&](const core::Fix& f) {
    seen.emplace_back(f.tag, f.t);
    return true;
  };
  EXPECT_EQ(store.ScanTracks({}, 0, 2e9, collect), 5);
  const std::vector<std::pair<std::string, double>> all = {
      {"a", kT0 + 1}, {"a", kT0 + 2}, {"b", kT0 + 1}, {"c", kT0 + 0.5}, {"c", kT0 + 1}};
  EXPECT_EQ(seen, all);
  seen.clear();
  EXPECT_EQ(store.ScanTracks({"c", "a", "c"}, kT0 + 0.9, kT0 + 1.5, collect), 2);
  // Tags sorted and deduplicated; only t in [kT0 + 0.9, kT0 + 1.5]: a at +1 and c at +1.
  const std::vector<std::pair<std::string, double>> some = {{"a", kT0 + 1}, {"c", kT0 + 1}};
  EXPECT_EQ(seen, some);
  int n = 0;
  EXPECT_EQ(store.ScanTracks({}, 0, 2e9, [&](const core::Fix&) { return ++n < 2; }), 2);
}

TEST(SqliteTrackStore, ReadersRunBesideTheWriterWithoutErrors) {
  TempDir dir;
  SqliteTrackStore store(dir.File("t.db"));
  std::atomic<bool> done{false};
  std::atomic<int> reads{0};
  std::atomic<int> failures{0};
  std::thread reader([&] {
    while (!done.load()) {
      try {
        const TrackPage page = store.Track("a", 0, 2e9, 50);
        if (page.points.size() > 50) failures++;
        store.LatestFixes();
        reads++;
      } catch (const DbError&) {
        failures++;
      }
    }
  });
  for (int b = 0; b < 50; ++b) {
    std::vector<core::Fix> fixes;
    for (int i = 0; i < 100; ++i) fixes.push_back(SampleFix("a", kT0 + b * 100 + i));
    store.Write(Batch(fixes));
  }
  testing::WaitFor([&] { return reads.load() > 0; });
  done = true;
  reader.join();
  EXPECT_EQ(failures.load(), 0);
  EXPECT_GT(reads.load(), 0);
  EXPECT_EQ(store.CountFixes(), 5000);
}

// Chunks of 7 fixes, sealed while a reader reads: each read is the track written so far, a prefix
// of it without a gap or a repeat (a seal moves a tail into a chunk between the two reads a
// reader makes: tail copy, then chunks below it).
TEST(SqliteTrackStore, AReaderSeesEachFixOnceWhileTailsAreSealed) {
  TempDir dir;
  SqliteOptions options;
  options.chunk_fixes = 7;
  SqliteTrackStore store(dir.File("t.db"), options);
  std::atomic<bool> done{false};
  std::atomic<int> reads{0};
  std::atomic<int> bad{0};
  std::thread reader([&] {
    while (!done.load()) {
      const TrackPage page = store.Track("a", 0, 2e9, 100000);
      for (std::size_t i = 0; i < page.points.size(); ++i) {
        if (page.points[i].t != kT0 + static_cast<double>(i)) {
          bad++;
          break;
        }
      }
      std::int64_t scanned = 0;
      store.ScanTrackJson({"a"}, 0, 2e9, [&](std::string_view) {
        ++scanned;
        return true;
      });
      if (scanned < static_cast<std::int64_t>(page.points.size())) bad++;  // it only grows
      reads++;
    }
  });
  for (int i = 0; i < 3000; i += 3) {
    store.Write(
        Batch({SampleFix("a", kT0 + i), SampleFix("a", kT0 + i + 1), SampleFix("a", kT0 + i + 2)}));
  }
  testing::WaitFor([&] { return reads.load() > 3; });
  done = true;
  reader.join();
  EXPECT_EQ(bad.load(), 0);
  EXPECT_EQ(store.Track("a", 0, 2e9, 100000).points.size(), 3000u);
  EXPECT_EQ(store.CountFixes(), 3000);
}

// A process that dies leaves its unsealed fixes in the log: the next open has them, in order, and
// a fix that arrives out of order inside a tail takes its place.
TEST(SqliteTrackStore, UnsealedFixesComeBackFromTheLogAtOpen) {
  TempDir dir;
  const std::string path = dir.File("t.db");
  SqliteOptions options;
  options.chunk_fixes = 4;  // a tag's first chunk closes at 2-4 fixes, later ones at 4
  {
    SqliteTrackStore store(path, options);
    store.Write(Batch({SampleFix("a", kT0 + 0), SampleFix("a", kT0 + 1), SampleFix("a", kT0 + 2),
                       SampleFix("a", kT0 + 3)}));
    store.Write(Batch({SampleFix("a", kT0 + 5, 5), SampleFix("b", kT0 + 9, 9)}));  // seals 0..3
    store.Write(Batch({SampleFix("a", kT0 + 4, 4), SampleFix("a", kT0 + 6, 6)}));  // 4 before 5
    // What the destructor seals is left unsealed here: a copy of the file as it is now is what a
    // crash would leave (WAL and all).
    store.Checkpoint();
    std::filesystem::copy_file(path, dir.File("crashed.db"));
  }
  Connection c(dir.File("crashed.db"), Connection::Mode::kReadOnly, 1000);
  EXPECT_EQ(c.QueryInt("SELECT n FROM track_chunks WHERE tag = 'a'", "test"), 4);  // 4..6: the log
  SqliteTrackStore reopened(dir.File("crashed.db"), options);
  const TrackPage a = reopened.Track("a", 0, 2e9, 100);
  ASSERT_EQ(a.points.size(), 7u);
  for (int i = 0; i < 7; ++i) EXPECT_EQ(a.points[static_cast<std::size_t>(i)].t, kT0 + i);
  ExpectSameFix(a.points[4], SampleFix("a", kT0 + 4, 4));
  ExpectSameFix(reopened.Track("b", 0, 2e9, 100).points.at(0), SampleFix("b", kT0 + 9, 9));
  EXPECT_EQ(reopened.CountFixes(), 8);
  EXPECT_EQ(reopened.LatestFixes().size(), 2u);
}

TEST(SqliteTrackStore, AChunkIsSealedAtItsAgeEvenWhenNotFull) {
  TempDir dir;
  const std::string path = dir.File("t.db");
  SqliteOptions options;
  options.chunk_fixes = 1000;
  options.chunk_max_age_s = 0.0;  // every Write seals what the previous ones left open
  SqliteTrackStore store(path, options);
  store.Write(Batch({SampleFix("a", kT0)}));
  store.Write(Batch({SampleFix("b", kT0)}));
  Connection c(path, Connection::Mode::kReadOnly, 1000);
  EXPECT_EQ(c.QueryInt("SELECT count(*) FROM track_chunks WHERE tag = 'a'", "test"), 1);
  EXPECT_EQ(c.QueryInt("SELECT count(*) FROM track_chunks WHERE tag = 'b'", "test"), 0);
  EXPECT_EQ(store.CountFixes(), 2);
}

TEST(SqliteTrackStore, AnInMemoryDatabaseIsRefusedBecauseReadersNeedAFile) {
  EXPECT_THROW(SqliteTrackStore(":memory:"), DbError);
}

// Tags that start together do not all seal in the same write: a tag's first chunk closes at a
// count between chunk_fixes / 2 and chunk_fixes (from a hash of its id), later ones at chunk_fixes.
TEST(SqliteTrackStore, TagsThatStartTogetherSealTheirFirstChunksSpreadOut) {
  TempDir dir;
  const std::string path = dir.File("t.db");
  SqliteOptions options;
  options.chunk_fixes = 32;
  SqliteTrackStore store(path, options);
  Connection c(path, Connection::Mode::kReadOnly, 1000);
  std::vector<std::int64_t> chunks;  // chunks in the file after each write
  for (int w = 0; w < 32 + 32; ++w) {
    store.Write(TagsAt(100, kT0 + w, w));
    chunks.push_back(c.QueryInt("SELECT count(*) FROM track_chunks", "test"));
  }
  EXPECT_EQ(chunks.at(14), 0);  // nothing seals below chunk_fixes / 2 (the 16th write seals)
  std::int64_t most = 0;        // most chunks sealed by one write
  for (std::size_t w = 1; w < chunks.size(); ++w) most = std::max(most, chunks[w] - chunks[w - 1]);
  EXPECT_LT(most, 30);
  EXPECT_GE(chunks.at(32), 100);  // every tag's first chunk by its 33rd fix
  EXPECT_EQ(store.CountFixes(), 64 * 100);
}

// Checkpoints run on the store's own thread: they happen (the file grows, the WAL does not), and
// the WAL starts again from its beginning instead of growing with every commit.
TEST(SqliteTrackStore, CheckpointsOffTheWriterKeepTheWalBounded) {
  TempDir dir;
  const std::string path = dir.File("t.db");
  SqliteOptions options;
  options.checkpoint_pages = 64;
  SqliteTrackStore store(path, options);
  double t = kT0;
  for (int w = 0; w < 400; ++w) {
    store.Write(TagsAt(50, t, w));
    t += 0.1;
  }
  // The last checkpoint may end after the last write: one more commit shows where the WAL is.
  testing::WaitFor([&] {
    store.Write(Batch({SampleFix("probe", t += 0.1)}));
    return store.Stats().wal_pages < 4 * 64;
  });
  const StoreStats stats = store.Stats();
  EXPECT_GT(stats.checkpoints, 0);
  EXPECT_EQ(stats.checkpoint_errors, 0);
  EXPECT_LT(stats.wal_pages, 4 * 64);  // restarted: a few commits since, not the whole run
  EXPECT_GT(stats.sqlite_memory_bytes, 0);
  EXPECT_GT(std::filesystem::file_size(path), std::uintmax_t{64 * 4096});
  EXPECT_GE(store.CountFixes(), 400 * 50 + 1);
}

}  // namespace
}  // namespace rtls::db
