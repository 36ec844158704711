#include "db/sqlite.h"

#include <sqlite3.h>

#include <cmath>
#include <cstring>
#include <limits>

namespace rtls::db::sqlite {

DbError SqliteError(sqlite3* db, int code, std::string_view context) {
  // The connection's message is more specific than the code's ("no such table: x").
  const char* msg = sqlite3_errstr(code);
  if (db != nullptr && (sqlite3_extended_errcode(db) & 0xff) == (code & 0xff)) {
    msg = sqlite3_errmsg(db);
  }
  std::string text = "sqlite error " + std::to_string(code) + " (" + msg + ")";
  const int primary = code & 0xff;
  // An I/O failure says little by itself ("disk I/O error"); the system's errno names the cause
  // (EROFS: a read-only remount, EIO: the device).
  if (db != nullptr &&
      (primary == SQLITE_IOERR || primary == SQLITE_FULL || primary == SQLITE_CANTOPEN)) {
    const int sys = sqlite3_system_errno(db);
    if (sys != 0) text += std::string(" [") + std::strerror(sys) + "]";
  }
  if (!context.empty()) {
    text += " in ";
    text += context;
  }
  return DbError(code, text, primary == SQLITE_BUSY || primary == SQLITE_LOCKED);
}

void Check(sqlite3* db, int code, std::string_view context) {
  if (code == SQLITE_OK || code == SQLITE_ROW || code == SQLITE_DONE) return;
  throw SqliteError(db, code, context);
}

Connection::Connection(const std::string& path, Mode mode, int busy_timeout_ms) {
  int flags = SQLITE_OPEN_NOMUTEX;  // one thread per connection (see the header)
  switch (mode) {
    case Mode::kReadWriteCreate:
      flags |= SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE;
      break;
    case Mode::kReadWrite:
      flags |= SQLITE_OPEN_READWRITE;
      break;
    case Mode::kReadOnly:
      flags |= SQLITE_OPEN_READONLY;
      break;
  }
  const int rc = sqlite3_open_v2(path.c_str(), &db_, flags, nullptr);
  if (rc != SQLITE_OK) {
    DbError error = SqliteError(db_, rc, "open " + path);
    sqlite3_close_v2(db_);  // a handle is returned even on failure
    db_ = nullptr;
    throw error;
  }
  sqlite3_extended_result_codes(db_, 1);
  sqlite3_busy_timeout(db_, busy_timeout_ms);
}

Connection::~Connection() {
  // close_v2 defers the close until the last statement is finalized, so order does not matter.
  if (db_ != nullptr) sqlite3_close_v2(db_);
}

void Connection::Exec(const char* sql, std::string_view context) {
  Check(db_, sqlite3_exec(db_, sql, nullptr, nullptr, nullptr), context);
}

std::int64_t Connection::QueryInt(const char* sql, std::string_view context) {
  try {
    Statement stmt(*this, sql);
    return stmt.Step() ? stmt.ColumnInt(0) : 0;
  } catch (const DbError& e) {
    throw DbError(e.code(), std::string(e.what()) + " (" + std::string(context) + ")",
                  e.transient());
  }
}

std::string Connection::QueryText(const char* sql, std::string_view context) {
  try {
    Statement stmt(*this, sql);
    return stmt.Step() ? std::string(stmt.ColumnText(0)) : std::string();
  } catch (const DbError& e) {
    throw DbError(e.code(), std::string(e.what()) + " (" + std::string(context) + ")",
                  e.transient());
  }
}

std::int64_t Connection::Changes() const { return sqlite3_changes64(db_); }

std::int64_t Connection::LastInsertRowid() const { return sqlite3_last_insert_rowid(db_); }

bool Connection::ReadOnly() const { return sqlite3_db_readonly(db_, "main") == 1; }

Statement::Statement(Connection& conn, std::string_view sql) : db_(conn.get()) {
  const int rc = sqlite3_prepare_v3(db_, sql.data(), static_cast<int>(sql.size()),
                                    SQLITE_PREPARE_PERSISTENT, &stmt_, nullptr);
  if (rc != SQLITE_OK) {
    throw SqliteError(db_, rc, "prepare \"" + std::string(sql.substr(0, 60)) + "\"");
  }
}

Statement::~Statement() { sqlite3_finalize(stmt_); }

void Statement::Bind(int i, double v) { Check(db_, sqlite3_bind_double(stmt_, i, v), "bind"); }

void Statement::Bind(int i, std::int64_t v) { Check(db_, sqlite3_bind_int64(stmt_, i, v), "bind"); }

void Statement::Bind(int i, std::string_view v) {
  Check(db_, sqlite3_bind_text64(stmt_, i, v.data(), v.size(), SQLITE_STATIC, SQLITE_UTF8), "bind");
}

void Statement::BindBlob(int i, std::string_view v) {
  Check(db_, sqlite3_bind_blob64(stmt_, i, v.data(), v.size(), SQLITE_STATIC), "bind");
}

void Statement::BindNull(int i) { Check(db_, sqlite3_bind_null(stmt_, i), "bind"); }

bool Statement::Step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  // The statement's SQL names what failed better than a generic context.
  const char* sql = sqlite3_sql(stmt_);
  DbError error = SqliteError(db_, rc, std::string(sql != nullptr ? sql : "").substr(0, 60));
  sqlite3_reset(stmt_);
  throw error;
}

void Statement::Reset() { sqlite3_reset(stmt_); }

double Statement::ColumnDouble(int i) const {
  if (sqlite3_column_type(stmt_, i) == SQLITE_NULL) {
    return std::numeric_limits<double>::quiet_NaN();  // SQLite stores a bound NaN as NULL
  }
  return sqlite3_column_double(stmt_, i);
}

std::int64_t Statement::ColumnInt(int i) const { return sqlite3_column_int64(stmt_, i); }

std::string_view Statement::ColumnText(int i) const {
  const unsigned char* text = sqlite3_column_text(stmt_, i);
  if (text == nullptr) return {};
  return std::string_view(reinterpret_cast<const char*>(text),
                          static_cast<std::size_t>(sqlite3_column_bytes(stmt_, i)));
}

std::string_view Statement::ColumnBlob(int i) const {
  const void* blob = sqlite3_column_blob(stmt_, i);
  if (blob == nullptr) return {};
  return std::string_view(static_cast<const char*>(blob),
                          static_cast<std::size_t>(sqlite3_column_bytes(stmt_, i)));
}

bool Statement::ColumnIsNull(int i) const { return sqlite3_column_type(stmt_, i) == SQLITE_NULL; }

Transaction::Transaction(Connection& conn, Kind kind) : conn_(conn) {
  conn_.Exec(kind == Kind::kImmediate ? "BEGIN IMMEDIATE" : "BEGIN DEFERRED", "begin transaction");
}

Transaction::~Transaction() {
  if (done_) return;
  // Best effort: after some errors (SQLITE_FULL) SQLite has already rolled back, and a destructor
  // must not throw.
  sqlite3_exec(conn_.get(), "ROLLBACK", nullptr, nullptr, nullptr);
}

void Transaction::Commit() {
  conn_.Exec("COMMIT", "commit");
  done_ = true;
}

}  // namespace rtls::db::sqlite
