#include "db/track_writer.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>

#include "db/sqlite.h"
#include "db/sqlite_track_store.h"
#include "db_test_util.h"

namespace rtls::db {
namespace {

using namespace std::chrono_literals;
using testing::SampleFix;
using testing::TempDir;
using testing::WaitFor;

constexpr double kT0 = 1765600000.0;

std::vector<core::Fix> Fixes(const std::string& tag, int n, double t0 = kT0) {
  std::vector<core::Fix> out;
  for (int i = 0; i < n; ++i) out.push_back(SampleFix(tag, t0 + 0.1 * i, i));
  return out;
}

// Passes everything to a real store, but fails the first `failures` writes with `code`.
class FlakyStore : public TrackStore {
 public:
  FlakyStore(TrackStore* inner, int failures, int code)
      : inner_(inner), left_(failures), code_(code) {}
  using TrackStore::Write;
  void Write(const WriteBatch* batches, std::size_t count) override {
    attempts_++;
    if (left_.load() > 0) {
      left_--;
      throw DbError(code_, "sqlite error " + std::to_string(code_) + " (injected)");
    }
    inner_->Write(batches, count);
  }
  std::int64_t DeleteOlderThan(double cutoff, std::int64_t max_rows) override {
    return inner_->DeleteOlderThan(cutoff, max_rows);
  }
  TrackPage Track(const std::string& tag, double from, double to, int limit) override {
    return inner_->Track(tag, from, to, limit);
  }
  std::vector<TagRecord> Tags() override { return inner_->Tags(); }
  std::optional<TagRecord> Tag(const std::string& id) override { return inner_->Tag(id); }
  std::vector<ItemRecord> Items() override { return inner_->Items(); }
  std::optional<ItemRecord> Item(const std::string& tag) override { return inner_->Item(tag); }
  std::vector<core::Fix> LatestFixes() override { return inner_->LatestFixes(); }
  std::int64_t ScanTracks(const std::vector<std::string>& tags, double from, double to,
                          const FixVisitor& visit) override {
    return inner_->ScanTracks(tags, from, to, visit);
  }
  std::int64_t CountFixes() override { return inner_->CountFixes(); }
  void FailForever() { left_ = 1 << 30; }
  void Heal() { left_ = 0; }
  int attempts() const { return attempts_.load(); }

 private:
  TrackStore* inner_;
  std::atomic<int> left_;
  std::atomic<int> attempts_{0};
  int code_;
};

TEST(TrackWriter, FlushesByTimeWhenFewRowsArrive) {
  TempDir dir;
  SqliteTrackStore store(dir.File("w.db"));
  TrackWriterOptions options;
  options.flush_interval = 50ms;
  options.batch_rows = 1000000;  // never reached: only the interval can flush
  TrackWriter writer(&store, options);
  ASSERT_TRUE(writer.TryEnqueue(Fixes("a", 3)));
  EXPECT_TRUE(WaitFor([&] { return store.CountFixes() == 3; }));
  // The counters are updated just after the commit a reader can already see: wait for them too.
  EXPECT_TRUE(WaitFor([&] { return writer.stats().batches == 1; }));
  EXPECT_EQ(writer.stats().queue_rows, 0u);
}

TEST(TrackWriter, FlushesByCountLongBeforeTheInterval) {
  TempDir dir;
  SqliteTrackStore store(dir.File("w.db"));
  TrackWriterOptions options;
  options.flush_interval = std::chrono::hours(1);  // only the count can flush within the test
  options.batch_rows = 100;
  TrackWriter writer(&store, options);
  for (int k = 0; k < 4; ++k) ASSERT_TRUE(writer.TryEnqueue(Fixes("a", 25, kT0 + 10 * k)));
  EXPECT_TRUE(WaitFor([&] { return store.CountFixes() == 100; }));
  EXPECT_TRUE(WaitFor([&] { return writer.stats().rows_written == 100; }));
  const TrackWriterStats stats = writer.stats();
  EXPECT_EQ(stats.rows_written, 100);
  EXPECT_EQ(stats.fixes_written, 100);
  EXPECT_GE(stats.batches, 1);
  EXPECT_GT(stats.max_write_ms, 0.0);
  EXPECT_TRUE(writer.health().ok);
}

TEST(TrackWriter, StopWritesEverythingAcceptedFirst) {
  TempDir dir;
  SqliteTrackStore store(dir.File("w.db"));
  TrackWriterOptions options;
  options.flush_interval = std::chrono::hours(1);
  options.batch_rows = 1000000;
  {
    TrackWriter writer(&store, options);
    for (int k = 0; k < 10; ++k) ASSERT_TRUE(writer.TryEnqueue(Fixes("a", 50, kT0 + 10 * k)));
    EXPECT_EQ(store.CountFixes(), 0);  // nothing due yet: an hour's interval, a huge batch size
    writer.Stop();
    EXPECT_EQ(writer.stats().rows_dropped, 0);
    EXPECT_FALSE(writer.TryEnqueue(Fixes("b", 1)));  // refused after Stop
  }
  EXPECT_EQ(store.CountFixes(), 500);
}

TEST(TrackWriter, TheDestructorFlushesToo) {
  TempDir dir;
  SqliteTrackStore store(dir.File("w.db"));
  TrackWriterOptions options;
  options.flush_interval = std::chrono::hours(1);
  {
    TrackWriter writer(&store, options);
    ASSERT_TRUE(writer.TryEnqueue(Fixes("a", 7)));
  }
  EXPECT_EQ(store.CountFixes(), 7);
}

TEST(TrackWriter, FlushWaitsUntilTheAcceptedRowsAreCommitted) {
  TempDir dir;
  SqliteTrackStore store(dir.File("w.db"));
  TrackWriterOptions options;
  options.flush_interval = std::chrono::hours(1);
  TrackWriter writer(&store, options);
  ASSERT_TRUE(writer.TryEnqueue(Fixes("a", 10)));
  EXPECT_TRUE(writer.Flush(10s));
  EXPECT_EQ(store.CountFixes(), 10);
  EXPECT_TRUE(writer.Flush(10s));  // nothing pending: at once
}

TEST(TrackWriter, KeepsRowsAndReportsUnhealthyWhileTheStoreFailsThenCatchesUp) {
  TempDir dir;
  SqliteTrackStore real(dir.File("w.db"));
  FlakyStore store(&real, 0, 13);  // 13: SQLITE_FULL
  store.FailForever();
  TrackWriterOptions options;
  options.flush_interval = 20ms;
  options.retry_initial = 5ms;
  options.retry_max = 20ms;
  TrackWriter writer(&store, options);
  ASSERT_TRUE(writer.TryEnqueue(Fixes("a", 40)));
  ASSERT_TRUE(WaitFor([&] { return writer.stats().errors >= 3; }));  // retried, with backoff
  EXPECT_GE(store.attempts(), 3);
  const StoreHealth sick = writer.health();
  EXPECT_FALSE(sick.ok);
  EXPECT_EQ(sick.code, 13);
  EXPECT_NE(sick.message.find("injected"), std::string::npos);
  EXPECT_EQ(writer.stats().queue_rows, 40u);  // kept, not dropped
  EXPECT_GE(writer.stats().errors, 3);
  ASSERT_TRUE(writer.TryEnqueue(Fixes("b", 10)));  // still accepted below capacity
  store.Heal();
  EXPECT_TRUE(writer.Flush(10s));
  EXPECT_EQ(real.CountFixes(), 50);
  EXPECT_TRUE(writer.health().ok);
  EXPECT_EQ(writer.stats().queue_rows, 0u);
}

TEST(TrackWriter, RefusesBatchesBeyondItsCapacityForBackpressure) {
  TempDir dir;
  SqliteTrackStore real(dir.File("w.db"));
  FlakyStore store(&real, 0, 13);
  store.FailForever();  // nothing drains, so the queue fills
  TrackWriterOptions options;
  options.queue_capacity = 100;
  options.flush_interval = 10ms;
  options.retry_initial = 5ms;
  options.stop_timeout = 50ms;
  TrackWriter writer(&store, options);
  EXPECT_TRUE(writer.TryEnqueue(Fixes("a", 60)));
  EXPECT_TRUE(writer.TryEnqueue(Fixes("b", 40)));    // exactly full
  EXPECT_FALSE(writer.TryEnqueue(Fixes("c", 1)));    // 101 > 100
  EXPECT_FALSE(writer.TryEnqueue(Fixes("d", 200)));  // larger than the whole queue
  EXPECT_EQ(writer.stats().rows_refused, 201);
  writer.Stop();  // gives up after stop_timeout, and says how many rows it lost
  EXPECT_EQ(writer.stats().rows_dropped, 100);
}

TEST(TrackWriter, AReadOnlyDatabaseMakesTheWriterUnhealthyAndKeepsTheRows) {
  TempDir dir;
  const std::string path = dir.File("ro.db");
  { SqliteTrackStore create(path); }
  SqliteOptions ro;
  ro.read_only = true;
  SqliteTrackStore store(path, ro);
  TrackWriterOptions options;
  options.flush_interval = 10ms;
  options.retry_initial = 5ms;
  options.stop_timeout = 100ms;
  TrackWriter writer(&store, options);
  ASSERT_TRUE(writer.TryEnqueue(Fixes("a", 5)));
  ASSERT_TRUE(WaitFor([&] { return !writer.health().ok; }));
  const StoreHealth health = writer.health();
  EXPECT_EQ(health.code & 0xff, 8);  // SQLITE_READONLY
  EXPECT_NE(health.message.find("readonly"), std::string::npos) << health.message;
  EXPECT_EQ(writer.stats().queue_rows, 5u);
  EXPECT_FALSE(writer.Flush(30ms));
  writer.Stop();
  EXPECT_EQ(writer.stats().rows_dropped, 5);
  EXPECT_EQ(store.CountFixes(), 0);
}

TEST(TrackWriter, RetriesThroughALockHeldByAnotherConnection) {
  TempDir dir;
  const std::string path = dir.File("busy.db");
  SqliteOptions so;
  so.busy_timeout_ms = 20;  // give up quickly, so the writer's own retry is what gets through
  SqliteTrackStore store(path, so);
  auto other = std::make_unique<sqlite::Connection>(path, sqlite::Connection::Mode::kReadWrite, 0);
  auto lock = std::make_unique<sqlite::Transaction>(*other);  // BEGIN IMMEDIATE: the write lock
  TrackWriterOptions options;
  options.flush_interval = 10ms;
  options.retry_initial = 5ms;
  options.retry_max = 20ms;
  TrackWriter writer(&store, options);
  ASSERT_TRUE(writer.TryEnqueue(Fixes("a", 20)));
  ASSERT_TRUE(WaitFor([&] { return writer.stats().errors >= 2; }));
  EXPECT_EQ(writer.health().code & 0xff, 5);  // SQLITE_BUSY
  lock.reset();                               // rolls back, releasing the lock
  EXPECT_TRUE(writer.Flush(10s));
  EXPECT_EQ(store.CountFixes(), 20);
  EXPECT_TRUE(writer.health().ok);
}

TEST(TrackWriter, RetentionDropsFixesOlderThanTheSettingInTheBackground) {
  TempDir dir;
  SqliteTrackStore store(dir.File("r.db"));
  const double now =
      std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  WriteBatch old_and_new;
  old_and_new.fixes = Fixes("a", 30, now - 3 * 86400.0);  // three days old
  for (const core::Fix& f : Fixes("a", 20, now - 60.0)) old_and_new.fixes.push_back(f);
  store.Write(old_and_new);
  TrackWriterOptions options;
  options.retention_days = 1.0;
  options.retention_chunk_rows = 7;  // several small deletes
  TrackWriter writer(&store, options);
  EXPECT_TRUE(WaitFor([&] { return store.CountFixes() == 20; }));
  EXPECT_TRUE(WaitFor([&] { return writer.stats().retention_deleted == 30; }));
  EXPECT_GE(store.Track("a", 0, 2e10, 100).points.front().t, now - 61.0);
}

TEST(TrackWriter, ItemsTagsAndRawReportsGoThroughTheSameQueue) {
  TempDir dir;
  SqliteTrackStore store(dir.File("w.db"));
  TrackWriter writer(&store);
  WriteBatch b;
  b.fixes = Fixes("pallet-1", 2);
  b.tags.push_back(TagRecord{"pallet-1", "item", 0, 0});
  b.items.push_back(
      ItemRecord{"pallet-1", core::Vec3(1, 2, 0), 0.05, kT0, "R01", "Z1", kT0, "at_rest", 1});
  b.raw.push_back(RawReport{0, "pallet-1", kT0, "ranges", R"({"type":"ranges"})"});
  ASSERT_TRUE(writer.TryEnqueue(std::move(b)));
  ASSERT_TRUE(writer.Flush(10s));
  EXPECT_EQ(writer.stats().rows_written, 5);
  EXPECT_EQ(store.Tag("pallet-1")->kind, "item");
  EXPECT_EQ(store.Item("pallet-1")->shelf, "R01");
}

}  // namespace
}  // namespace rtls::db
