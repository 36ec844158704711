// The read connections of SqliteTrackStore (internal to db/): a pool of read-only connections,
// each with its prepared statements, opened on demand up to SqliteOptions::read_connections
// (db/connection_pool.h). Thread safe.
#pragma once

#include <memory>
#include <string>
#include <unordered_map>
#include <vector>

#include "db/connection_pool.h"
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

// The store's pool: each connection opened read-only with ApplyReadPragmas. ReadPool::Lease
// borrows one.
class ReadPool : public ConnectionPool<ReadConnection> {
 public:
  ReadPool(std::string path, const SqliteOptions& options);
};

}  // namespace rtls::db::sqlite_store
