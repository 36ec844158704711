// The write path of SqliteTrackStore (internal to db/): one transaction a Write. Its fixes are
// appended as one row of binary records to track_log and, after the commit, to their tags'
// tails; tails that are full or too old are sealed into chunks (db/sqlite_chunks.h) in the same
// transaction, late fixes merged into their chunks, and log rows no open tail needs deleted. At
// open, ReplayLog puts the log's fixes back into the tails. One writer at a time (mutex()).
#pragma once

#include <cstdint>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <utility>

#include "db/sqlite.h"
#include "db/sqlite_checkpointer.h"
#include "db/sqlite_chunks.h"
#include "db/sqlite_store_common.h"
#include "db/sqlite_tails.h"
#include "db/sqlite_track_store.h"

namespace rtls::db::sqlite_store {

class WritePath {
 public:
  // `writer` (migrated) and `tails` must outlive this.
  WritePath(std::string path, const SqliteOptions& options, sqlite::Connection* writer,
            Tails* tails);
  // A Write waits for `checkpointer`'s hold (it holds mutex()); it must outlive this.
  void SetCheckpointer(Checkpointer* checkpointer) { checkpointer_ = checkpointer; }

  // One transaction: the batches' rows, the tails due for sealing (every tail when `seal_all`,
  // and those holding a fix older than `seal_older_than`), late fixes merged, the log trimmed.
  // Memory (tails, caches) changes only after the commit.
  void Write(const WriteBatch* batches, std::size_t count, bool seal_all,
             double seal_older_than = -kInf);
  // TrackStore::DeleteOlderThan.
  std::int64_t DeleteOlderThan(double cutoff, std::int64_t max_rows);
  // Open: the log rows into the tails (fixes a chunk already holds are skipped).
  void ReplayLog();
  // Held by a Write; a checkpoint's last round holds it too.
  std::mutex& mutex() { return mu_; }

 private:
  // What the writer knows of a tag: one lookup a fix.
  struct WriterTag {
    double last_t1 = -kInf;  // t1 of its last chunk (-infinity: none) ...
    bool t1_loaded = false;  // ... once read from the file
    bool known = false;      // it has a tags row
    Tail* tail = nullptr;    // its entry in the tails (node pointers are stable), null when none
    int seal = -1;           // its index in the running Write's seals, -1 when not sealed
    bool had_tail = false;   // a tail was opened for it since the store was opened
  };

  sqlite::Statement& W(const char* sql) { return *statements_.at(sql); }
  int SealAt(const std::string& tag, WriterTag* w) const;
  double LastT1(WriterTag& w, const std::string& tag);
  void AppendToTail(const std::string& tag, double t, WriterTag* w, std::string_view record,
                    std::int64_t log_id, Clock::time_point now);

  const std::string path_;
  const SqliteOptions options_;
  sqlite::Connection* writer_;
  Tails* tails_;
  Checkpointer* checkpointer_ = nullptr;
  Chunks chunks_;

  std::mutex mu_;  // Write / DeleteOlderThan: one at a time even if misused
  std::unordered_map<const char*, std::unique_ptr<sqlite::Statement>> statements_;
  // The writer's own state (under mu_): what it knows of the file.
  std::unordered_map<std::string, WriterTag> wtags_;
  std::unordered_set<std::string> full_;                          // tails holding seal_at fixes
  std::deque<std::pair<std::uint64_t, std::string>> open_order_;  // tails by age (generation, tag)
  std::uint64_t generations_ = 0;
  std::int64_t log_floor_ = 0;  // every log row below this is deleted
  std::string log_buf_;
};

}  // namespace rtls::db::sqlite_store
