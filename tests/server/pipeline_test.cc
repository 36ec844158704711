// The pipeline's admission under overload (CONTRACT.md section 7, issue #7): ingest that the
// engine or the writer cannot get into the file within the flush interval is refused (503) rather
// than accepted and late. The engine or the writer is stalled by hand (a query that blocks the
// worker; another connection's write lock with a long busy timeout), so every refusal below follows
// from the state the test set up, and no assertion depends on how fast this machine is.
#include "server/pipeline.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <future>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "db/sqlite.h"
#include "db/sqlite_track_store.h"
#include "db/track_writer.h"
#include "server/ingest.h"
#include "test_harness.h"

namespace rtls::server {
namespace {

using namespace std::chrono_literals;
using testing::Eventually;
using testing::TempDir;

constexpr double kT0 = 1765600000.0;

double WallNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// `n` exact range epochs of `tag` standing at (5, 5), 0.1 s apart from `t0`: one fix each.
std::vector<core::Measurement> Epochs(const std::string& tag, double t0, int n) {
  std::vector<core::Measurement> out;
  for (int k = 0; k < n; ++k) {
    core::RangeEpoch e;
    e.tag = tag;
    e.t = t0 + 0.1 * k;
    for (int i = 0; i < 4; ++i)
      e.ranges.push_back({testing::kAnchorIds[i], testing::Dist(i, 5, 5), {}, {}});
    out.emplace_back(std::move(e));
  }
  return out;
}

// Blocks the engine worker (a query runs on it) until Release(); the queue behind it then ages.
class WorkerStall {
 public:
  explicit WorkerStall(Pipeline* pipeline) {
    std::shared_future<void> gate = gate_.get_future().share();
    std::promise<void>* entered = &entered_;
    runner_ = std::thread([pipeline, gate, entered] {
      pipeline->Query<int>(
          [gate, entered](const core::Engine&) {
            entered->set_value();
            gate.wait();
            return 0;
          },
          std::chrono::hours(1));
    });
    entered_.get_future().wait();  // the worker is inside the query now
  }
  ~WorkerStall() { Release(); }
  void Release() {
    if (!released_) gate_.set_value();
    released_ = true;
    if (runner_.joinable()) runner_.join();
  }

 private:
  std::promise<void> gate_;
  std::promise<void> entered_;
  bool released_ = false;
  std::thread runner_;
};

// Fixes the sink saw, by tag.
struct SeenFixes {
  std::mutex mu;
  std::map<std::string, std::set<double>> by_tag;
  std::size_t Count() {
    std::lock_guard<std::mutex> lock(mu);
    std::size_t n = 0;
    for (const auto& [tag, ts] : by_tag) n += ts.size();
    return n;
  }
};

TEST(PipelineAdmission, TheBudgetIsHalfTheWritersFlushIntervalUnlessSet) {
  TempDir dir;
  db::SqliteTrackStore store(dir.path() + "/p.db");
  db::TrackWriterOptions wo;
  wo.flush_interval = 300ms;
  db::TrackWriter writer(&store, wo);
  Metrics metrics;
  EXPECT_EQ(Pipeline(testing::TestSite(), {}, {}, &writer, &metrics).max_queue_age(), 150ms);
  PipelineOptions set;
  set.max_queue_age = 0ms;  // explicitly off
  EXPECT_EQ(Pipeline(testing::TestSite(), {}, set, &writer, &metrics).max_queue_age(), 0ms);
  EXPECT_EQ(Pipeline(testing::TestSite(), {}, {}, nullptr, &metrics).max_queue_age(), 0ms);
}

TEST(PipelineAdmission, AStalledEngineMakesSubmitRefuseByAgeLongBeforeTheQueueIsFull) {
  Metrics metrics;
  PipelineOptions options;
  options.queue_capacity = 100000;
  options.max_queue_age = 20ms;
  Pipeline pipeline(testing::TestSite(), {}, options, nullptr, &metrics);
  SeenFixes seen;
  pipeline.SetOutputSink([&seen](const core::EngineOutput& out) {
    std::lock_guard<std::mutex> lock(seen.mu);
    for (const core::Fix& f : out.fixes) seen.by_tag[f.tag].insert(f.t);
  });
  pipeline.Start();
  std::size_t accepted = 0;
  {
    WorkerStall stall(&pipeline);
    ASSERT_EQ(pipeline.Submit(Epochs("a", kT0, 10), WallNow()), SubmitResult::kQueued);
    accepted += 10;
    // Within the budget more is admitted; once the first batch has waited longer than 20 ms
    // (the worker is held, so it only ages), everything is refused by age.
    SubmitResult last = SubmitResult::kQueued;
    double t = kT0 + 1.0;
    ASSERT_TRUE(Eventually(
        [&] {
          last = pipeline.Submit(Epochs("a", t, 10), WallNow());
          if (last == SubmitResult::kQueued) {
            accepted += 10;
            t += 1.0;
          }
          return last != SubmitResult::kQueued;
        },
        10s));
    EXPECT_EQ(last, SubmitResult::kQueueLate);
    EXPECT_GE(pipeline.queue_age_seconds(), 0.020);
    // The queue holds a tiny fraction of its capacity: the length limit would have admitted it.
    EXPECT_EQ(pipeline.queue_depth(), accepted);
    EXPECT_LT(pipeline.queue_depth() + 10, options.queue_capacity);
    EXPECT_EQ(pipeline.Submit(Epochs("a", t, 10), WallNow()), SubmitResult::kQueueLate);
  }
  // Released: the queue drains, its age is 0, and ingest is admitted again.
  ASSERT_TRUE(pipeline.WaitProcessed(30s));
  EXPECT_EQ(pipeline.queue_age_seconds(), 0.0);
  EXPECT_EQ(pipeline.Submit(Epochs("a", kT0 + 1e4, 10), WallNow()), SubmitResult::kQueued);
  accepted += 10;
  ASSERT_TRUE(pipeline.WaitProcessed(30s));
  // Nothing accepted was lost: one fix per accepted epoch.
  EXPECT_EQ(metrics.engine_refused.load(), 0);
  EXPECT_EQ(seen.Count(), accepted);
}

TEST(PipelineAdmission, AReportReceivedLongBeforeItsSubmitCountsAsAtTheBudget) {
  // A batch whose receive time is already older than the budget (a slow decode, a skewed
  // clock) is admitted, but the next waits until the engine has handed it on.
  Metrics metrics;
  PipelineOptions options;
  options.max_queue_age = 50ms;
  Pipeline pipeline(testing::TestSite(), {}, options, nullptr, &metrics);
  pipeline.Start();
  {
    WorkerStall stall(&pipeline);
    ASSERT_EQ(pipeline.Submit(Epochs("b", kT0, 1), WallNow() - 3600.0), SubmitResult::kQueued);
    // Its age is clamped to the budget, 50 ms, not an hour.
    const double age = pipeline.queue_age_seconds();
    EXPECT_GE(age, 0.050);
    EXPECT_LT(age, 3000.0);
    EXPECT_EQ(pipeline.Submit(Epochs("b", kT0 + 1, 1), WallNow()), SubmitResult::kQueueLate);
  }
  ASSERT_TRUE(pipeline.WaitProcessed(30s));
  EXPECT_EQ(pipeline.Submit(Epochs("b", kT0 + 2, 1), WallNow()), SubmitResult::kQueued);
}

TEST(PipelineAdmission, AWriterBehindItsFlushIntervalMakesSubmitRefuseWhileTheStoreIsHealthy) {
  TempDir dir;
  const std::string path = dir.path() + "/p.db";
  db::SqliteOptions so;
  so.busy_timeout_ms = 600000;  // the writer waits for the lock (no error) until it is released
  db::SqliteTrackStore store(path, so);
  db::TrackWriterOptions wo;
  wo.flush_interval = 50ms;
  db::TrackWriter writer(&store, wo);
  Metrics metrics;
  Pipeline pipeline(testing::TestSite(), {}, {}, &writer, &metrics);
  pipeline.Start();
  std::vector<std::pair<std::string, double>> accepted;
  auto submit = [&](const std::string& tag, double t0, int n) {
    const SubmitResult r = pipeline.Submit(Epochs(tag, t0, n), WallNow());
    if (r == SubmitResult::kQueued) {
      for (int k = 0; k < n; ++k) accepted.emplace_back(tag, t0 + 0.1 * k);
    }
    return r;
  };
  {
    // Another connection holds the write lock: the writer's transaction waits in SQLite's busy
    // handler, so its rows only age, and health stays ok.
    db::sqlite::Connection holder(path, db::sqlite::Connection::Mode::kReadWrite, 1000);
    holder.Exec("BEGIN IMMEDIATE", "hold the write lock");
    ASSERT_EQ(submit("c", kT0, 20), SubmitResult::kQueued);
    ASSERT_TRUE(pipeline.WaitProcessed(30s));  // handed to the writer
    ASSERT_TRUE(Eventually([&] { return writer.stats().oldest_row_age_ms > 50.0; }, 30s));
    EXPECT_EQ(submit("c", kT0 + 10, 20), SubmitResult::kStoreFull);
    EXPECT_TRUE(writer.health().ok) << writer.health().message;
    EXPECT_LT(writer.stats().queue_rows + 20, writer.stats().queue_capacity);
    // The engine itself is idle: it is the writer's age that refused.
    EXPECT_EQ(pipeline.queue_age_seconds(), 0.0);
    holder.Exec("ROLLBACK", "release the write lock");
  }
  ASSERT_TRUE(writer.Flush(30s));
  EXPECT_EQ(writer.stats().oldest_row_age_ms, 0.0);
  EXPECT_EQ(submit("c", kT0 + 20, 20), SubmitResult::kQueued);
  pipeline.Stop();
  writer.Stop();
  // Everything accepted is in the file.
  std::set<double> stored;
  for (const core::Fix& f : store.Track("c", 0, 1e300, 100000).points) stored.insert(f.t);
  for (const auto& [tag, t] : accepted) EXPECT_EQ(stored.count(t), 1u) << tag << " t=" << t;
  EXPECT_EQ(stored.size(), accepted.size());
}

TEST(PipelineAdmission, AnIngestRefusedByAgeSays503WhyAndWhenToRetryInTheBodyToo) {
  Metrics metrics;
  PipelineOptions options;
  options.max_queue_age = 20ms;
  Pipeline pipeline(testing::TestSite(), {}, options, nullptr, &metrics);
  pipeline.Start();
  DecodeContext context;
  context.site = pipeline.site().get();
  const Ingestor ingestor(&pipeline, &metrics, context);
  const nlohmann::json first = {testing::RangesReport("d", kT0, 5, 5)};
  const nlohmann::json second = {testing::RangesReport("d", kT0 + 1, 5, 5)};
  {
    WorkerStall stall(&pipeline);
    ASSERT_EQ(ingestor.Handle(first.dump(), false).status, 202);
    ASSERT_TRUE(Eventually([&] { return pipeline.queue_age_seconds() >= 0.020; }, 10s));
    const IngestReply reply = ingestor.Handle(second.dump(), false);
    EXPECT_EQ(reply.status, 503);
    EXPECT_EQ(reply.retry_after_s, 1);  // HTTP sends it as Retry-After
    const nlohmann::json body = nlohmann::json::parse(reply.body);
    EXPECT_EQ(body["code"], "overloaded");
    EXPECT_EQ(body["retry_after_s"], 1);  // a /ws/ingest client has no header
    EXPECT_NE(body["error"].get<std::string>().find("engine is behind"), std::string::npos)
        << reply.body;
    EXPECT_NE(body["error"].get<std::string>().find("20 ms"), std::string::npos) << reply.body;
  }
  EXPECT_EQ(ingestor.refused(SubmitResult::kQueueLate), 1);
  EXPECT_EQ(ingestor.refused(SubmitResult::kQueueFull), 0);
  EXPECT_EQ(metrics.ingest_overloaded.load(), 1);
  ASSERT_TRUE(pipeline.WaitProcessed(30s));
  EXPECT_EQ(ingestor.Handle(second.dump(), false).status, 202);  // the retry is accepted
}

}  // namespace
}  // namespace rtls::server
