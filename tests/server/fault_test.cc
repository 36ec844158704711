// Storage faults against the real rtls-server binary, run as a child process on a temporary
// database (CONTRACT.md section 7; issue #7):
//   - kill -9 during heavy ingest, paced and unpaced (overload: the server answers 503 for what
//     it cannot store within the flush interval): the file opens, integrity_check is ok, and every
//     report answered 202 more than one flush interval before the kill has its fix in the file;
//   - disk full (the child's RLIMIT_FSIZE, so no root is needed; raised again with prlimit):
//     /healthz 503 naming the error, /metrics rtls_db_healthy 0 and the error counter, ingest 503
//     with Retry-After; once the limit is lifted the writer recovers and nothing answered 202 is
//     lost;
//   - a write lock held by another connection for longer than busy_timeout: the same, with
//     SQLITE_BUSY;
//   - a filesystem gone read-only under the running server (fault_preload.cc: file writes fail
//     with EROFS on demand): the same;
//   - chmod a-w of the file and folder under a running server: no effect until the next start;
//     a start on a file or in a folder the server cannot write is refused, naming the file.
//     Permissions do not bind root: as root the child runs as nobody.
// No test asserts a time: waits are bounded polls of the server's own answers.
#include <grp.h>
#include <signal.h>
#include <sqlite3.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "db/sqlite_track_store.h"
#include "server_process.h"
#include "test_harness.h"

namespace rtls::server {
namespace {

using Clock = std::chrono::steady_clock;
using testing::ChildOptions;
using testing::Eventually;
using testing::kServerBinary;
using testing::RangesReport;
using testing::ServerProcess;
using testing::TempDir;

constexpr double kT0 = 1765600000.0;
constexpr int kFlushMs = 200;  // the default flush_interval the child runs with

void WriteText(const std::string& path, const std::string& text) {
  FILE* f = std::fopen(path.c_str(), "w");
  ASSERT_NE(f, nullptr) << path;
  std::fputs(text.c_str(), f);
  std::fclose(f);
}

#ifdef RTLS_FAULT_PRELOAD
constexpr const char* kFaultPreload = RTLS_FAULT_PRELOAD;
#else
constexpr const char* kFaultPreload = nullptr;
#endif

// Reports of `tags` tags moving slowly inside the test site, one per tag per step: each report is
// its own epoch and gives one fix at its own t.
struct Acked {
  std::string tag;
  double t;
};

class Ingest {
 public:
  // Tags "<prefix>0".."<prefix>(tags-1)": one Ingest per client, so that each tag's times only grow
  // (the engine refuses a report older than the tag's last).
  explicit Ingest(int tags, std::string prefix = "fault-")
      : tags_(tags), prefix_(std::move(prefix)) {}
  // One body of `steps` x tags reports, and the (tag, t) it carries.
  std::string Body(int steps, std::vector<Acked>* carried) {
    nlohmann::json body = nlohmann::json::array();
    for (int s = 0; s < steps; ++s, ++step_) {
      for (int k = 0; k < tags_; ++k) {
        const std::string tag = prefix_ + std::to_string(k);
        const double t = kT0 + 0.01 * step_;
        const double x = 5.0 + 10.0 * (0.5 + 0.5 * std::sin(0.001 * step_ + k));
        const double y = 5.0 + 10.0 * (0.5 + 0.5 * std::cos(0.001 * step_ + k));
        body.push_back(RangesReport(tag, t, x, y));
        carried->push_back({tag, t});
      }
    }
    return body.dump();
  }

 private:
  int tags_;
  std::string prefix_;
  int step_ = 0;
};

// Every (tag, t) of `acked` that has no fix in the file at `db`.
std::vector<Acked> Missing(const std::string& db, const std::vector<Acked>& acked) {
  db::SqliteOptions options;
  options.read_only = true;
  db::SqliteTrackStore store(db, options);
  std::map<std::string, std::set<double>> stored;
  std::vector<Acked> missing;
  for (const Acked& a : acked) {
    auto it = stored.find(a.tag);
    if (it == stored.end()) {
      std::set<double>& ts = stored[a.tag];
      double from = -1e300;
      for (;;) {
        const db::TrackPage page = store.Track(a.tag, from, 1e300, 100000);
        for (const core::Fix& f : page.points) ts.insert(f.t);
        if (!page.next) break;
        from = *page.next;
      }
      it = stored.find(a.tag);
    }
    if (it->second.count(a.t) == 0) missing.push_back(a);
  }
  return missing;
}

std::string IntegrityCheck(const std::string& db) {
  sqlite3* c = nullptr;
  if (sqlite3_open_v2(db.c_str(), &c, SQLITE_OPEN_READWRITE, nullptr) != SQLITE_OK) {
    sqlite3_close(c);
    return "cannot open";
  }
  std::string result;
  sqlite3_stmt* s = nullptr;
  if (sqlite3_prepare_v2(c, "PRAGMA integrity_check", -1, &s, nullptr) == SQLITE_OK) {
    while (sqlite3_step(s) == SQLITE_ROW) {
      result += reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
    }
  }
  sqlite3_finalize(s);
  sqlite3_close(c);
  return result;
}

double Metric(const std::string& text, const std::string& name) {
  const std::string key = "\n" + name + " ";
  const std::size_t at = ("\n" + text).find(key);
  if (at == std::string::npos) return -1.0;
  return std::atof(text.c_str() + at + key.size() - 1);
}

class FaultTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (kServerBinary == nullptr) GTEST_SKIP() << "RTLS_SERVER_BINARY not defined by the build";
    site_ = dir_.path() + "/site.json";
    db_ = dir_.path() + "/faults.db";
    WriteText(site_, testing::kSiteJson);
  }
  TempDir dir_;
  std::string site_;
  std::string db_;
};

// kill -9 while `clients` clients ingest (paced: a 20 ms pause after each answer; unpaced: as fast
// as the server answers, retrying 503s), then: the file is intact, every report answered 202 more
// than one flush interval before the kill has its fix in it, and the server restarts on it.
void KillNineDuringIngest(const std::string& site, const std::string& db, int clients, bool paced) {
  std::vector<std::pair<Clock::time_point, std::vector<Acked>>> acked;  // reply time, reports
  Clock::time_point killed_at;
  std::atomic<int> refused{0};
  {
    ServerProcess server(site, db);
    ASSERT_GT(server.port(), 0) << "the server did not start";
    std::mutex mu;
    std::atomic<bool> stop{false};
    std::atomic<int> answered{0};
    std::vector<std::thread> threads;
    for (int c = 0; c < clients; ++c) {
      threads.emplace_back([&, c] {
        auto client = server.Client();
        Ingest ingest(10, "client" + std::to_string(c) + "-");
        std::vector<Acked> carried;
        std::string body;
        while (!stop.load()) {
          if (carried.empty()) body = ingest.Body(5, &carried);  // else: retry the refused body
          const httplib::Result res = client->Post("/api/v1/reports", body, "application/json");
          const Clock::time_point at = Clock::now();
          if (!res) break;  // the server is gone
          if (res->status == 202) {
            std::lock_guard<std::mutex> lock(mu);
            acked.emplace_back(at, std::move(carried));
            carried.clear();
            answered.fetch_add(1);
          } else if (res->status == 503) {
            refused.fetch_add(1);
            EXPECT_TRUE(res->has_header("Retry-After"));
          } else {
            ADD_FAILURE() << "ingest answered " << res->status << ": " << res->body;
            break;
          }
          // Paced at about 2 500 reports/s a client: heavy for the writer (batches of 1000 rows
          // several times a second) yet within what the engine keeps up with on a loaded 2-core
          // machine. Unpaced, the engine or the writer falls behind and the admission by age
          // answers 503 (without it the db queue lagged 0.2-0.6 s: 17 450 of 177 950 due reports
          // were not in the file in one of three runs, 12 850 and 42 550 of ~180 000 in two of
          // two with 4 clients on the schema v3 store).
          if (paced) std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
      });
    }
    // Ingest for a while (until 300 bodies = 15 000 reports are in; unpaced, which is over in a
    // fraction of a second, 4 000 bodies = 200 000 reports: ~3 s here, ~45 s under ASan; with
    // fewer the writer is seldom behind yet), then kill -9.
    const int bodies = paced ? 300 : 4000;
    EXPECT_TRUE(Eventually([&] { return answered.load() >= bodies; }, std::chrono::seconds(300)));
    {
      const httplib::Result m = server.Client()->Get("/metrics");
      if (m) {
        std::printf(
            "before the kill: engine queue %.0f (age %.3f s, max %.3f s), db queue %.0f "
            "rows (age %.3f s); 503s: engine full %.0f, engine late %.0f, store %.0f\n",
            Metric(m->body, "rtls_engine_queue_depth"),
            Metric(m->body, "rtls_engine_queue_age_seconds"),
            Metric(m->body, "rtls_engine_queue_max_age_seconds"),
            Metric(m->body, "rtls_db_queue_rows"), Metric(m->body, "rtls_db_queue_age_seconds"),
            Metric(m->body, "rtls_ingest_503_engine_full_total"),
            Metric(m->body, "rtls_ingest_503_engine_late_total"),
            Metric(m->body, "rtls_ingest_503_store_total"));
      }
    }
    {
      std::lock_guard<std::mutex> lock(mu);
      killed_at = Clock::now();
      const int status = server.Kill(SIGKILL);
      EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
    }
    stop = true;
    for (std::thread& t : threads) t.join();
  }
  // The file as the kill left it (nothing has opened it since).
  EXPECT_EQ(IntegrityCheck(db), "ok");
  std::vector<Acked> due;
  std::size_t later = 0;
  for (const auto& [at, reports] : acked) {
    if (at + std::chrono::milliseconds(kFlushMs) < killed_at) {
      due.insert(due.end(), reports.begin(), reports.end());
    } else {
      later += reports.size();
    }
  }
  ASSERT_GT(due.size(), 1000u);
  const std::vector<Acked> missing = Missing(db, due);
  EXPECT_TRUE(missing.empty()) << missing.size() << " of " << due.size()
                               << " reports acknowledged > flush interval before the kill have no "
                                  "fix, e.g. "
                               << missing.front().tag << " t=" << std::to_string(missing.front().t);
  std::printf(
      "kill -9 (%d clients, %s): %zu of %zu reports due in the file are there; %zu more "
      "acknowledged within the last flush interval; %d bodies refused with 503\n",
      clients, paced ? "paced" : "unpaced", due.size() - missing.size(), due.size(), later,
      refused.load());
  // And the server starts again on the same file and serves it.
  ServerProcess again(site, db);
  ASSERT_GT(again.port(), 0) << "the server did not restart on the killed file";
  auto client = again.Client();
  const httplib::Result health = client->Get("/healthz");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200) << health->body;
  const httplib::Result track = client->Get("/api/v1/tags/" + due.front().tag + "/track?limit=10");
  ASSERT_TRUE(track);
  EXPECT_EQ(track->status, 200);
  EXPECT_EQ(nlohmann::json::parse(track->body)["points"].size(), 10u);
}

TEST_F(FaultTest, KillNineDuringHeavyIngestLosesNoFixAcknowledgedAFlushIntervalBefore) {
  KillNineDuringIngest(site_, db_, 2, /*paced=*/true);
}

// Overload: 8 clients as fast as the server answers, more than it stores within the flush interval
// on a 2-core machine (in every run seen the db writer's age refused 1 500-2 800 bodies). What the
// server cannot get into the file within the flush interval it refuses (503, retried by the
// clients), so the same holds. That the refusals themselves follow from a queue's age, and not
// from how fast this machine is, tests/server/pipeline_test.cc shows with a stalled engine and
// writer.
TEST_F(FaultTest, KillNineDuringUnpacedOverloadLosesNoFixAcknowledgedAFlushIntervalBefore) {
  KillNineDuringIngest(site_, db_, 8, /*paced=*/false);
}

// Drives a fault that makes the store fail, then clears it: shared by disk full and busy.
void ExpectUnhealthyThenRecovered(ServerProcess& server, const std::string& db,
                                  const std::function<void()>& clear, const char* what) {
  auto client = server.Client();
  Ingest ingest(5);
  std::vector<Acked> acked;
  int retry_after = 0, refused_bare = 0;
  bool unhealthy = false;
  // Ingest until the writer fails and /healthz says so (bounded).
  const bool failed = Eventually(
      [&] {
        std::vector<Acked> carried;
        const httplib::Result res =
            client->Post("/api/v1/reports", ingest.Body(20, &carried), "application/json");
        if (!res) return false;
        if (res->status == 202) {
          acked.insert(acked.end(), carried.begin(), carried.end());
        } else if (res->status == 503) {
          if (res->has_header("Retry-After")) {
            ++retry_after;
          } else {
            ++refused_bare;
          }
        }
        const httplib::Result h = client->Get("/healthz");
        unhealthy = h && h->status == 503;
        return unhealthy;
      },
      std::chrono::seconds(60));
  ASSERT_TRUE(failed) << what << ": /healthz never turned 503 (" << acked.size() << " accepted)";
  const httplib::Result health = client->Get("/healthz");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 503);
  const nlohmann::json hj = nlohmann::json::parse(health->body);
  EXPECT_EQ(hj["code"], "db_unhealthy") << health->body;
  EXPECT_NE(hj["error"].get<std::string>().find("sqlite error"), std::string::npos) << health->body;
  std::printf("%s: /healthz %d %s\n", what, health->status, health->body.c_str());
  const httplib::Result metrics = client->Get("/metrics");
  ASSERT_TRUE(metrics);
  EXPECT_EQ(Metric(metrics->body, "rtls_db_healthy"), 0.0);
  EXPECT_GE(Metric(metrics->body, "rtls_db_write_errors_total"), 1.0);
  // While it lasts, ingest is refused with 503 and Retry-After, not accepted and dropped.
  {
    std::vector<Acked> carried;
    const httplib::Result res =
        client->Post("/api/v1/reports", ingest.Body(1, &carried), "application/json");
    ASSERT_TRUE(res);
    EXPECT_EQ(res->status, 503) << res->body;
    EXPECT_TRUE(res->has_header("Retry-After"));
    if (res->status == 202) acked.insert(acked.end(), carried.begin(), carried.end());
  }
  EXPECT_EQ(refused_bare, 0);
  clear();
  // The writer retries with backoff (at most retry_max = 5 s apart) and recovers by itself.
  EXPECT_TRUE(Eventually(
      [&] {
        const httplib::Result h = client->Get("/healthz");
        return h && h->status == 200;
      },
      std::chrono::seconds(30)))
      << what << ": the writer did not recover";
  // Ingest works again.
  {
    std::vector<Acked> carried;
    const httplib::Result res =
        client->Post("/api/v1/reports", ingest.Body(2, &carried), "application/json");
    ASSERT_TRUE(res);
    EXPECT_EQ(res->status, 202) << res->body;
    if (res->status == 202) acked.insert(acked.end(), carried.begin(), carried.end());
  }
  // A clean stop flushes; then every report ever answered 202 has its fix in the file.
  const int status = server.Kill(SIGTERM);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  ASSERT_GT(acked.size(), 0u);
  const std::vector<Acked> missing = Missing(db, acked);
  EXPECT_TRUE(missing.empty()) << what << ": " << missing.size() << " of " << acked.size()
                               << " accepted reports have no fix";
  EXPECT_EQ(IntegrityCheck(db), "ok");
  std::printf(
      "%s: %zu reports accepted, all in the file after recovery; %d refused with "
      "Retry-After meanwhile\n",
      what, acked.size(), retry_after);
}

TEST_F(FaultTest, ADiskFullMakesHealthAndIngestSay503AndTheWriterRecoversWithoutLoss) {
  // About 1.5 MB of WAL: a few thousand fixes fit before the "disk" is full.
  ChildOptions options;
  options.fsize_limit = 1536 * 1024;
  ServerProcess server(site_, db_, options);
  ASSERT_GT(server.port(), 0) << "the server did not start";
  const pid_t pid = server.pid();
  ExpectUnhealthyThenRecovered(
      server, db_,
      [pid] {
        rlimit lim{RLIM_INFINITY, RLIM_INFINITY};
        ASSERT_EQ(prlimit(pid, RLIMIT_FSIZE, &lim, nullptr), 0) << std::strerror(errno);
      },
      "disk full");
}

TEST_F(FaultTest, AWriteLockHeldByAnotherProcessMakesTheWriterWaitThenRecoverWithoutLoss) {
  ServerProcess server(site_, db_);
  ASSERT_GT(server.port(), 0) << "the server did not start";
  // Another connection takes the write lock and keeps it for longer than the server's
  // busy_timeout (5 s), so the writer's attempts fail with SQLITE_BUSY and are retried.
  sqlite3* holder = nullptr;
  ASSERT_EQ(sqlite3_open_v2(db_.c_str(), &holder, SQLITE_OPEN_READWRITE, nullptr), SQLITE_OK);
  ASSERT_EQ(sqlite3_exec(holder, "BEGIN IMMEDIATE", nullptr, nullptr, nullptr), SQLITE_OK);
  ExpectUnhealthyThenRecovered(
      server, db_,
      [holder] {
        ASSERT_EQ(sqlite3_exec(holder, "ROLLBACK", nullptr, nullptr, nullptr), SQLITE_OK);
      },
      "write lock held");
  sqlite3_close(holder);
}

TEST_F(FaultTest,
       AFilesystemGoneReadOnlyMakesHealthAndIngestSay503AndTheWriterRecoversWithoutLoss) {
  if (kFaultPreload == nullptr) GTEST_SKIP() << "RTLS_FAULT_PRELOAD not defined by the build";
  // While `flag` exists the child's file writes fail with EROFS (tests/server/fault_preload.cc),
  // as after a read-only remount; the server started (and created its file) before that.
  const std::string flag = dir_.path() + "/read-only";
  ChildOptions options;
  options.env = {{"LD_PRELOAD", kFaultPreload}, {"RTLS_FAULT_EROFS_FLAG", flag}};
  // An instrumented (ASan) server would refuse a preload ahead of its runtime.
  const char* asan = std::getenv("ASAN_OPTIONS");
  options.env.emplace_back("ASAN_OPTIONS",
                           std::string(asan != nullptr ? asan : "") + ":verify_asan_link_order=0");
  ServerProcess server(site_, db_, options);
  ASSERT_GT(server.port(), 0) << "the server did not start: " << server.startup_output();
  WriteText(flag, "");
  ExpectUnhealthyThenRecovered(
      server, db_, [&flag] { ASSERT_EQ(std::remove(flag.c_str()), 0) << std::strerror(errno); },
      "read-only filesystem");
}

// chmod and root: a root test process ignores file permissions, so the server runs as nobody then.
constexpr int kNobody = 65534;

// Starts the server as `uid` (-1: this user); skips the test when the child could not run as it.
#define START_OR_SKIP(server, uid)                                                             \
  do {                                                                                         \
    if ((server).port() == 0) {                                                                \
      const int st = (server).Wait();                                                          \
      if ((uid) >= 0 && WIFEXITED(st) && (WEXITSTATUS(st) == 126 || WEXITSTATUS(st) == 127)) { \
        GTEST_SKIP() << "cannot run the server as uid " << (uid) << " (root ignores chmod)";   \
      }                                                                                        \
      FAIL() << "the server did not start: " << (server).startup_output();                     \
    }                                                                                          \
  } while (false)

TEST_F(FaultTest, ADatabaseFileMadeReadOnlyUnderARunningServerIsStillWrittenUntilItsNextStart) {
  // SQLite keeps the descriptors it opened for writing: a chmod (file or folder) under a running
  // server changes nothing until the next start; nothing accepted is lost meanwhile.
  const int uid = geteuid() == 0 ? kNobody : -1;
  ASSERT_EQ(chmod(dir_.path().c_str(), 0777), 0);
  ChildOptions options;
  options.uid = uid;
  std::vector<Acked> acked;
  {
    ServerProcess server(site_, db_, options);
    START_OR_SKIP(server, uid);
    auto client = server.Client();
    Ingest ingest(5);
    // One body, sent again while the server refuses it for backpressure (503 + Retry-After: the
    // writer behind its flush interval, as it can be under a sanitizer on a loaded machine).
    auto post = [&] {
      std::vector<Acked> carried;
      const std::string body = ingest.Body(20, &carried);
      int status = -1;
      Eventually([&] {
        const httplib::Result res = client->Post("/api/v1/reports", body, "application/json");
        status = res ? res->status : -1;
        return !(res && res->status == 503 && res->has_header("Retry-After"));
      });
      if (status == 202) acked.insert(acked.end(), carried.begin(), carried.end());
      return status;
    };
    EXPECT_EQ(post(), 202);
    ASSERT_EQ(chmod(db_.c_str(), 0444), 0);
    ASSERT_EQ(chmod(dir_.path().c_str(), 0555), 0);
    for (int k = 0; k < 5; ++k) EXPECT_EQ(post(), 202);
    EXPECT_TRUE(Eventually([&] {
      const httplib::Result m = client->Get("/metrics");
      return m && Metric(m->body, "rtls_db_queue_rows") == 0.0;
    }));
    const httplib::Result health = client->Get("/healthz");
    ASSERT_TRUE(health);
    EXPECT_EQ(health->status, 200) << health->body;
    const int status = server.Kill(SIGTERM);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  }
  ASSERT_EQ(chmod(dir_.path().c_str(), 0755), 0);
  ASSERT_EQ(chmod(db_.c_str(), 0644), 0);
  const std::vector<Acked> missing = Missing(db_, acked);
  EXPECT_TRUE(missing.empty()) << missing.size() << " of " << acked.size()
                               << " accepted reports have no fix";
  std::printf("chmod under a running server: %zu reports accepted, all in the file\n",
              acked.size());
}

// SQLite opens a file it may not write read-only without an error; the store refuses that, or the
// server would start, answer the first body 202, never store it (the connection stays read-only
// after a chmod back) and drop it at stop. An operator sees the path and the cause at once.
TEST_F(FaultTest, AServerRefusesToStartOnADatabaseFileItCannotWriteNamingIt) {
  const int uid = geteuid() == 0 ? kNobody : -1;
  ASSERT_EQ(chmod(dir_.path().c_str(), 0777), 0);
  ChildOptions options;
  options.uid = uid;
  {
    ServerProcess first(site_, db_, options);  // creates the file
    START_OR_SKIP(first, uid);
    first.Kill(SIGTERM);
  }
  ASSERT_EQ(chmod(db_.c_str(), 0444), 0);
  {
    ServerProcess refused(site_, db_, options);
    if (refused.port() > 0) {
      refused.Kill(SIGTERM);
      FAIL() << "the server started on a read-only database";
    }
    const int status = refused.Wait();
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << status;
    EXPECT_NE(refused.startup_output().find(db_), std::string::npos) << refused.startup_output();
    EXPECT_NE(refused.startup_output().find("read-only"), std::string::npos)
        << refused.startup_output();
    std::printf("start on a read-only file: %s", refused.startup_output().c_str());
  }
  ASSERT_EQ(chmod(db_.c_str(), 0644), 0);
  ServerProcess again(site_, db_, options);
  ASSERT_GT(again.port(), 0) << again.startup_output();
  const httplib::Result health = again.Client()->Get("/healthz");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200) << health->body;
}

TEST_F(FaultTest, AServerRefusesToStartWhenTheDatabasesFolderIsReadOnlyNamingTheFile) {
  // SQLite creates the -wal and -shm files beside the database: without them it cannot open it.
  const int uid = geteuid() == 0 ? kNobody : -1;
  ASSERT_EQ(chmod(dir_.path().c_str(), 0777), 0);
  ChildOptions options;
  options.uid = uid;
  {
    ServerProcess first(site_, db_, options);  // creates the file; a clean stop removes the -wal
    START_OR_SKIP(first, uid);
    const int status = first.Kill(SIGTERM);
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  }
  ASSERT_EQ(chmod(dir_.path().c_str(), 0555), 0);
  ServerProcess refused(site_, db_, options);
  if (refused.port() > 0) {
    refused.Kill(SIGTERM);
    chmod(dir_.path().c_str(), 0755);
    FAIL() << "the server started in a read-only folder";
  }
  const int status = refused.Wait();
  ASSERT_EQ(chmod(dir_.path().c_str(), 0755), 0);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 1) << status;
  const std::string& said = refused.startup_output();
  EXPECT_NE(said.find("--db " + db_), std::string::npos) << said;
  EXPECT_NE(said.find("readonly"), std::string::npos) << said;
  std::printf("start in a read-only folder: %s", refused.startup_output().c_str());
}

}  // namespace
}  // namespace rtls::server
