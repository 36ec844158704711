// RAII over the SQLite C API, for db/'s own sources (the public headers only forward-declare):
// a connection, a prepared statement and a transaction that rolls back unless committed, as in
// SQLiteCpp. Every failure goes through SqliteError, the one helper that turns an SQLite code into
// a DbError with the code, SQLite's message and what was being done.
// Thread safety: one Connection (and its Statements) is used by one thread at a time.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include "db/error.h"

struct sqlite3;
struct sqlite3_stmt;

namespace rtls::db::sqlite {

// "sqlite error 13 (database or disk is full) in <context>". `db` may be null (open failures).
DbError SqliteError(sqlite3* db, int code, std::string_view context);
// Throws SqliteError unless `code` is SQLITE_OK, SQLITE_ROW or SQLITE_DONE.
void Check(sqlite3* db, int code, std::string_view context);

class Connection {
 public:
  enum class Mode { kReadWriteCreate, kReadWrite, kReadOnly };
  // `busy_timeout_ms`: how long a statement waits for a lock before SQLITE_BUSY.
  Connection(const std::string& path, Mode mode, int busy_timeout_ms);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  // Runs one or more statements that return no rows of interest.
  void Exec(const char* sql, std::string_view context);
  // The first column of the first row of `sql` as an integer (0 when no row).
  std::int64_t QueryInt(const char* sql, std::string_view context);
  std::string QueryText(const char* sql, std::string_view context);
  std::int64_t Changes() const;
  std::int64_t LastInsertRowid() const;
  bool ReadOnly() const;
  sqlite3* get() const { return db_; }

 private:
  sqlite3* db_ = nullptr;
};

class Statement {
 public:
  // Prepared once, kept (SQLITE_PREPARE_PERSISTENT) and reset between uses.
  Statement(Connection& conn, std::string_view sql);
  ~Statement();
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;

  // Parameters are 1-based. Text is bound without a copy: it must stay alive until the Step
  // that uses it has returned.
  void Bind(int i, double v);
  void Bind(int i, std::int64_t v);
  void Bind(int i, int v) { Bind(i, static_cast<std::int64_t>(v)); }
  void Bind(int i, std::string_view v);
  void BindBlob(int i, std::string_view v);  // as Bind: no copy
  void BindNull(int i);
  // Advances: true with a row to read, false when done. Throws on error.
  bool Step();
  // Ends the statement's use (and its read snapshot); bindings are kept.
  void Reset();

  // Columns are 0-based. A NULL reads as NaN / 0 / "".
  double ColumnDouble(int i) const;
  std::int64_t ColumnInt(int i) const;
  std::string_view ColumnText(int i) const;
  std::string_view ColumnBlob(int i) const;
  bool ColumnIsNull(int i) const;

 private:
  sqlite3* db_;
  sqlite3_stmt* stmt_ = nullptr;
};

// Resets a statement at the end of a scope, also when a throw leaves it.
class ScopedReset {
 public:
  explicit ScopedReset(Statement& stmt) : stmt_(stmt) {}
  ~ScopedReset() { stmt_.Reset(); }
  ScopedReset(const ScopedReset&) = delete;
  ScopedReset& operator=(const ScopedReset&) = delete;

 private:
  Statement& stmt_;
};

// BEGIN IMMEDIATE (takes the write lock at once, so a busy wait happens here and not halfway
// through) or DEFERRED; ROLLBACK in the destructor unless Commit() succeeded.
class Transaction {
 public:
  enum class Kind { kDeferred, kImmediate };
  explicit Transaction(Connection& conn, Kind kind = Kind::kImmediate);
  ~Transaction();
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;
  void Commit();

 private:
  Connection& conn_;
  bool done_ = false;
};

}  // namespace rtls::db::sqlite
