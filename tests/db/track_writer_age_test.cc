// The writer ages rows by their receive time (WriteBatch::recv_t), not by when it was handed them:
// time a batch spent upstream (the engine queue) counts against its flush interval (CONTRACT.md
// section 7). Intervals of an hour make "not yet due" and "due at once" independent of this
// machine's speed.
#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <vector>

#include "db/sqlite_track_store.h"
#include "db/track_writer.h"
#include "db_test_util.h"

namespace rtls::db {
namespace {

using namespace std::chrono_literals;
using testing::SampleFix;
using testing::TempDir;
using testing::WaitFor;

constexpr double kT0 = 1765600000.0;

double WallNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

WriteBatch Batch(const std::string& tag, int n, double recv_t) {
  WriteBatch b;
  for (int i = 0; i < n; ++i) b.fixes.push_back(SampleFix(tag, kT0 + 0.1 * i, i));
  b.recv_t = recv_t;
  return b;
}

TrackWriterOptions HourInterval() {
  TrackWriterOptions options;
  options.flush_interval = std::chrono::hours(1);
  options.batch_rows = 1000000;  // never reached: only age can flush
  return options;
}

TEST(TrackWriterAge, ABatchReceivedAFlushIntervalAgoIsWrittenAtOnce) {
  TempDir dir;
  SqliteTrackStore store(dir.File("w.db"));
  TrackWriter writer(&store, HourInterval());
  // Received 2 h ago: past the hour's interval before the writer even got it.
  ASSERT_TRUE(writer.TryEnqueue(Batch("old", 5, WallNow() - 7200.0)));
  EXPECT_TRUE(WaitFor([&] { return store.CountFixes() == 5; }));
}

TEST(TrackWriterAge, AFreshBatchWaitsForItsIntervalAndAnOldOneBehindItTakesItAlong) {
  TempDir dir;
  SqliteTrackStore store(dir.File("w.db"));
  TrackWriter writer(&store, HourInterval());
  ASSERT_TRUE(writer.TryEnqueue(Batch("fresh", 3, WallNow())));
  // Nothing is due for 45 minutes; the row's age is that of a just-received row.
  const TrackWriterStats before = writer.stats();
  EXPECT_EQ(before.queue_rows, 3u);
  EXPECT_LT(before.oldest_row_age_ms, 600000.0);
  EXPECT_EQ(store.CountFixes(), 0);
  // A batch queued behind it but received an hour and a half ago is due now (the queue is not
  // ordered by receive time): the writer takes the whole queue.
  ASSERT_TRUE(writer.TryEnqueue(Batch("late", 4, WallNow() - 5400.0)));
  EXPECT_TRUE(WaitFor([&] { return store.CountFixes() == 7; }));
  EXPECT_TRUE(WaitFor([&] { return writer.stats().queue_rows == 0; }));
  EXPECT_EQ(writer.stats().oldest_row_age_ms, 0.0);
}

TEST(TrackWriterAge, TheOldestRowsAgeCountsFromItsReceiveTimeClampedToTheInterval) {
  TempDir dir;
  SqliteTrackStore store(dir.File("w.db"));
  TrackWriterOptions options = HourInterval();
  TrackWriter writer(&store, options);
  // Received 10 minutes ago: its age is at least that (it only grows).
  ASSERT_TRUE(writer.TryEnqueue(Batch("a", 2, WallNow() - 600.0)));
  const double age = writer.stats().oldest_row_age_ms;
  EXPECT_GE(age, 600000.0);
  EXPECT_LT(age, 3600000.0);
  EXPECT_EQ(store.CountFixes(), 0);
  // A receive time in the future (a skewed clock) ages from now, not from before it was sent.
  SqliteTrackStore other_store(dir.File("other.db"));
  TrackWriter other(&other_store, options);
  ASSERT_TRUE(other.TryEnqueue(Batch("b", 2, WallNow() + 600.0)));
  EXPECT_LT(other.stats().oldest_row_age_ms, 600000.0);
  EXPECT_EQ(other_store.CountFixes(), 0);
}

}  // namespace
}  // namespace rtls::db
