#include "db/sqlite_checkpointer.h"

#include <sqlite3.h>

#include <algorithm>
#include <chrono>
#include <utility>

#include "db/sqlite_store_common.h"

namespace rtls::db::sqlite_store {

using sqlite::Connection;

Checkpointer::Checkpointer(std::string path, const SqliteOptions& options, Connection* writer,
                           std::mutex* write_mu)
    : path_(std::move(path)), options_(options), writer_(writer), write_mu_(write_mu) {}

Checkpointer::~Checkpointer() { Stop(); }

// SQLite calls this after each of the writer's commits (in the writer's thread) with the WAL's
// length in pages; installing it turns SQLite's auto-checkpoint off for the connection.
int Checkpointer::OnWalCommit(void* arg, sqlite3* /*db*/, const char* /*schema*/, int pages) {
  Checkpointer& c = *static_cast<Checkpointer*>(arg);
  bool wake = false;
  {
    std::lock_guard<std::mutex> lock(c.mu_);
    c.stats_.wal_pages = pages;
    wake = pages >= c.options_.checkpoint_pages && !c.wanted_;
    if (wake) c.wanted_ = true;
  }
  if (wake) c.cv_.notify_all();
  return SQLITE_OK;
}

void Checkpointer::Start() {
  conn_ =
      std::make_unique<Connection>(path_, Connection::Mode::kReadWrite, options_.busy_timeout_ms);
  // A connection opens the file (and learns it is in WAL mode) on its first read; until then a
  // checkpoint on it does nothing.
  conn_->QueryInt("PRAGMA schema_version", "open the checkpoint connection");
  sqlite3_wal_hook(writer_->get(), &Checkpointer::OnWalCommit, this);
  thread_ = std::thread([this] { Loop(); });
}

void Checkpointer::AwaitHold() {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait(lock, [this] { return !hold_; });
}

void Checkpointer::Stop() {
  if (!thread_.joinable()) return;
  {
    std::lock_guard<std::mutex> lock(mu_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

StoreStats Checkpointer::stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  return stats_;
}

// One PASSIVE checkpoint: copies what is committed, without waiting for anyone. Returns false
// when it failed (counted, as a full disk or an I/O error would be; the next commit past
// checkpoint_pages tries again, and the WAL keeps every page meanwhile).
bool Checkpointer::Round(int* wal, int* copied) {
  std::lock_guard<std::mutex> run(run_mu_);
  const int rc =
      sqlite3_wal_checkpoint_v2(conn_->get(), nullptr, SQLITE_CHECKPOINT_PASSIVE, wal, copied);
  std::lock_guard<std::mutex> lock(mu_);
  stats_.checkpoints += 1;
  // SQLITE_BUSY: another process's connection checkpoints (a sqlite3 shell closing): not ours.
  if (rc != SQLITE_OK && rc != SQLITE_BUSY) stats_.checkpoint_errors += 1;
  return rc == SQLITE_OK;
}

void Checkpointer::Loop() {
  for (;;) {
    {
      std::unique_lock<std::mutex> lock(mu_);
      cv_.wait(lock, [this] { return stop_ || wanted_; });
      if (stop_) return;
    }
    const Clock::time_point start = Clock::now();
    int wal = 0, copied = 0;
    // The writer commits while a round runs: rounds until little is left (each copies what
    // was committed during the one before) ...
    const auto behind = [&] {
      std::lock_guard<std::mutex> lock(mu_);
      return stats_.wal_pages - copied;  // pages committed since the round's start
    };
    bool ok = Round(&wal, &copied);
    for (int i = 0; ok && i < 4 && behind() > options_.checkpoint_pages / 4; ++i) {
      ok = Round(&wal, &copied);
    }
    double held_ms = 0.0;
    if (ok) {
      // ... then the rest with the writer held between two writes: the checkpoint completes,
      // and the next write starts the WAL again from its beginning. (The flag, not write_mu
      // alone: a writer that writes back to back would take the mutex again at once.)
      {
        std::lock_guard<std::mutex> lock(mu_);
        hold_ = true;
      }
      {
        std::lock_guard<std::mutex> hold(*write_mu_);
        const Clock::time_point held = Clock::now();
        Round(&wal, &copied);
        held_ms = std::chrono::duration<double, std::milli>(Clock::now() - held).count();
      }
      {
        std::lock_guard<std::mutex> lock(mu_);
        hold_ = false;
      }
      cv_.notify_all();
    }
    const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
    std::lock_guard<std::mutex> lock(mu_);
    wanted_ = false;
    stats_.checkpoint_last_ms = ms;
    stats_.checkpoint_max_ms = std::max(stats_.checkpoint_max_ms, ms);
    stats_.writer_held_max_ms = std::max(stats_.writer_held_max_ms, held_ms);
  }
}

}  // namespace rtls::db::sqlite_store
