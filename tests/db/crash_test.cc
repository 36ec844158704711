// A process killed (SIGKILL) in the middle of writing leaves a file that opens, passes quick_check
// and holds every row the writer had reported committed (WAL + synchronous=NORMAL survive a process
// crash; only a power loss may lose the last commits).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>

#include "db/sqlite_track_store.h"
#include "db/track_writer.h"
#include "db_test_util.h"

namespace rtls::db {
namespace {

using testing::SampleFix;
using testing::TempDir;

TEST(Crash, AKilledWriterLeavesEveryCommittedRowInAFileThatOpens) {
  TempDir dir;
  const std::string path = dir.File("crash.db");
  { SqliteTrackStore create(path); }
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    // The child writes until it is killed, reporting after each Flush how many rows are committed.
    close(fds[0]);
    SqliteTrackStore store(path);
    TrackWriterOptions options;
    options.flush_interval = std::chrono::milliseconds(20);
    TrackWriter writer(&store, options);
    double t = 1765600000.0;
    for (std::int64_t committed = 0;;) {
      std::vector<core::Fix> fixes;
      for (int i = 0; i < 200; ++i, t += 0.1) fixes.push_back(SampleFix("agv-1", t, i));
      if (writer.TryEnqueue(std::move(fixes))) committed += 200;
      if (writer.Flush(std::chrono::seconds(10))) {
        if (write(fds[1], &committed, sizeof committed) != sizeof committed) _exit(1);
      }
    }
  }
  close(fds[1]);
  std::int64_t reported = 0, value = 0;
  // Kill it mid-stream: after it reported 5000 committed rows it is still writing more.
  while (reported < 5000 && read(fds[0], &value, sizeof value) == sizeof value) reported = value;
  kill(child, SIGKILL);
  int status = 0;
  waitpid(child, &status, 0);
  close(fds[0]);
  ASSERT_TRUE(WIFSIGNALED(status));
  ASSERT_GE(reported, 5000);
  SqliteTrackStore reopened(path);  // runs quick_check; throws if the file were damaged
  EXPECT_GE(reopened.CountFixes(), reported);
  EXPECT_EQ(reopened.LatestFixes().size(), 1u);
}

}  // namespace
}  // namespace rtls::db
