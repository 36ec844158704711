// RAII over libpq, for db/'s own sources (no public header includes libpq): a connection, a
// result, a transaction that rolls back unless committed, and COPY FROM STDIN. Every failure goes
// through PgError, the one helper that turns a libpq failure into a DbError with the SQLSTATE,
// PostgreSQL's message and what was being done.
// Thread safety: one Connection is used by one thread at a time.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "db/error.h"

struct pg_conn;
struct pg_result;

namespace rtls::db::pg {

// A result; frees it in its destructor.
class Result {
 public:
  explicit Result(pg_result* r = nullptr) : r_(r) {}
  ~Result();
  Result(Result&& o) noexcept : r_(o.r_) { o.r_ = nullptr; }
  Result& operator=(Result&& o) noexcept;
  Result(const Result&) = delete;
  Result& operator=(const Result&) = delete;

  int rows() const;
  bool IsNull(int row, int col) const;
  std::string_view Text(int row, int col) const;  // "" when NULL
  double Double(int row, int col) const;          // NaN when NULL
  std::int64_t Int(int row, int col) const;       // 0 when NULL
  bool Bool(int row, int col) const;              // 't'
  std::int64_t Affected() const;                  // rows a DELETE/INSERT/UPDATE touched
  pg_result* get() const { return r_; }

 private:
  pg_result* r_;
};

class Connection {
 public:
  // `conninfo`: a postgresql:// URI or key=value string (libpq's). Throws DbError (transient) when
  // the server cannot be reached.
  explicit Connection(std::string conninfo);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  // Reconnects when the connection went bad (the server restarted); true when it did. Throws when
  // the server still cannot be reached.
  bool EnsureOpen();
  // Runs `sql` (one or more statements, no parameters); throws unless it succeeded.
  Result Exec(const std::string& sql, std::string_view context);
  // Runs one statement with text parameters (nullptr: NULL); throws unless it succeeded.
  Result Exec(const std::string& sql, const std::vector<const char*>& params,
              std::string_view context);
  // The same, as a statement prepared on this connection at its first use (keyed by its text;
  // prepared again after a reconnect): a statement run at every write or read is planned once.
  Result ExecPrepared(const std::string& sql, const std::vector<const char*>& params,
                      std::string_view context);
  // COPY ... FROM STDIN (text format) with `data` as its rows (each ending in a newline).
  void CopyIn(const std::string& copy_sql, std::string_view data, std::string_view context);
  pg_conn* get() const { return conn_; }

 private:
  void Connect();
  std::string conninfo_;
  pg_conn* conn_ = nullptr;
  std::unordered_map<std::string, std::string> prepared_;  // statement text -> its name
};

// BEGIN; ROLLBACK in the destructor unless Commit() succeeded.
class Transaction {
 public:
  explicit Transaction(Connection& conn);
  ~Transaction();
  Transaction(const Transaction&) = delete;
  Transaction& operator=(const Transaction&) = delete;
  void Commit();

 private:
  Connection& conn_;
  bool done_ = false;
};

// Appends `v` escaped for COPY's text format (backslash, tab, newline, carriage return).
void AppendCopyText(std::string_view v, std::string* out);
// Appends a double in the shortest text that reads back as the same double ("NaN", "Infinity").
void AppendCopyDouble(double v, std::string* out);

// One element of a text[] literal "{...}": `v` double-quoted with '"' and '\\' escaped.
void AppendArrayElement(std::string_view v, std::string* out);
// {"a","b c"}: every element quoted (COPY-escape it afterwards where it goes into COPY).
void AppendArrayLiteral(const std::vector<std::string>& v, std::string* out);

}  // namespace rtls::db::pg
