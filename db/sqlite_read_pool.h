// The read connections of SqliteTrackStore (internal to db/): a pool of read-only connections,
// each with its prepared statements, opened on demand up to SqliteOptions::read_connections.
// A Lease borrows one for a scope; a scope without a free one waits. Thread safe.
#pragma once

#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <unordered_map>
#include <vector>

#include "db/sqlite.h"
#include "db/sqlite_track_store.h"

namespace rtls::db::sqlite_store {

// The per-connection pragmas of every connection of the store (cache, temp store, memory map).
void ApplyReadPragmas(sqlite::Connection& conn, const SqliteOptions& options);

// A read connection with its prepared statements, kept for the store's life.
struct ReadConnection {
  ReadConnection(const std::string& path, int busy_timeout_ms);
  // The statement of `sql`, prepared on first use; keyed by the literal's address (pass the same
  // constant each time).
  sqlite::Statement& Prepare(const char* sql);
  sqlite::Connection conn;
  std::unordered_map<const char*, std::unique_ptr<sqlite::Statement>> statements;
};

class ReadPool {
 public:
  ReadPool(std::string path, const SqliteOptions& options);

  class Lease {
   public:
    explicit Lease(ReadPool* pool) : pool_(pool), conn_(pool->Acquire()) {}
    ~Lease() { pool_->Release(conn_); }
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    ReadConnection& operator*() const { return *conn_; }
    ReadConnection* operator->() const { return conn_; }

   private:
    ReadPool* pool_;
    ReadConnection* conn_;
  };

 private:
  ReadConnection* Acquire();
  void Release(ReadConnection* conn);

  const std::string path_;
  const SqliteOptions options_;
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<std::unique_ptr<ReadConnection>> all_;
  std::vector<ReadConnection*> free_;
};

}  // namespace rtls::db::sqlite_store
