#include "db/sqlite_read_pool.h"

#include <utility>

namespace rtls::db::sqlite_store {

using sqlite::Connection;
using sqlite::Statement;

void ApplyReadPragmas(Connection& conn, const SqliteOptions& options) {
  const std::string cache = "PRAGMA cache_size = -" + std::to_string(options.cache_kib);
  conn.Exec(cache.c_str(), "set cache size");
  conn.Exec("PRAGMA temp_store = MEMORY", "set temp store");
  const std::string mmap = "PRAGMA mmap_size = " + std::to_string(options.mmap_bytes);
  conn.Exec(mmap.c_str(), "set mmap size");
}

ReadConnection::ReadConnection(const std::string& path, int busy_timeout_ms)
    : conn(path, Connection::Mode::kReadOnly, busy_timeout_ms) {}

Statement& ReadConnection::Prepare(const char* sql) {
  auto it = statements.find(sql);
  if (it == statements.end()) {
    it = statements.emplace(sql, std::make_unique<Statement>(conn, sql)).first;
  }
  return *it->second;
}

ReadPool::ReadPool(std::string path, const SqliteOptions& options)
    : ConnectionPool<ReadConnection>(options.read_connections, [path = std::move(path), options] {
        auto conn = std::make_unique<ReadConnection>(path, options.busy_timeout_ms);
        ApplyReadPragmas(conn->conn, options);
        return conn;
      }) {}

}  // namespace rtls::db::sqlite_store
