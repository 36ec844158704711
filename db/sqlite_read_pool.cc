#include "db/sqlite_read_pool.h"

#include <algorithm>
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
    : path_(std::move(path)), options_(options) {}

ReadConnection* ReadPool::Acquire() {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    if (!free_.empty()) {
      ReadConnection* conn = free_.back();
      free_.pop_back();
      return conn;
    }
    if (static_cast<int>(all_.size()) < std::max(1, options_.read_connections)) {
      all_.push_back(std::make_unique<ReadConnection>(path_, options_.busy_timeout_ms));
      ReadConnection* conn = all_.back().get();
      ApplyReadPragmas(conn->conn, options_);
      return conn;
    }
    cv_.wait(lock);
  }
}

void ReadPool::Release(ReadConnection* conn) {
  {
    std::lock_guard<std::mutex> lock(mu_);
    free_.push_back(conn);
  }
  cv_.notify_one();
}

}  // namespace rtls::db::sqlite_store
