// The WAL checkpointer of SqliteTrackStore (internal to db/): checkpoints run on a thread of
// their own with their own connection, started once a commit leaves the WAL at
// options.checkpoint_pages pages, so a commit is a WAL append and nothing else. Their last round
// holds the writer (its mutex, and AwaitHold() before it) for a moment so that the WAL can start
// again from its beginning. Also keeps the store's checkpoint statistics.
#pragma once

#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "db/sqlite.h"
#include "db/sqlite_track_store.h"

namespace rtls::db::sqlite_store {

class Checkpointer {
 public:
  // `writer` and `write_mu` (the write path's connection and mutex) must outlive this.
  Checkpointer(std::string path, const SqliteOptions& options, sqlite::Connection* writer,
               std::mutex* write_mu);
  ~Checkpointer();  // Stop()
  Checkpointer(const Checkpointer&) = delete;
  Checkpointer& operator=(const Checkpointer&) = delete;

  // Opens the checkpoint connection, hooks the writer's commits and starts the thread.
  void Start();
  void Stop();
  // A write waits here (before write_mu) while a checkpoint's last round holds the writer.
  void AwaitHold();
  // Held by whoever checkpoints: one checkpoint at a time (the thread's, the store's Checkpoint()).
  std::mutex& run_mutex() { return run_mu_; }
  StoreStats stats() const;

 private:
  static int OnWalCommit(void* arg, sqlite3* db, const char* schema, int pages);
  bool Round(int* wal, int* copied);
  void Loop();

  const std::string path_;
  const SqliteOptions options_;
  sqlite::Connection* writer_;
  std::mutex* write_mu_;
  std::unique_ptr<sqlite::Connection> conn_;  // the checkpointer's own connection
  std::mutex run_mu_;
  mutable std::mutex mu_;  // the fields below
  std::condition_variable cv_;
  bool wanted_ = false;
  bool hold_ = false;  // the last round runs: writes wait
  bool stop_ = false;
  StoreStats stats_;
  std::thread thread_;
};

}  // namespace rtls::db::sqlite_store
