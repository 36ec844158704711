#include "db/pg.h"

#include <libpq-fe.h>

#include <charconv>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <utility>

namespace rtls::db::pg {
namespace {

// Conditions that may clear by themselves: connection (08), transaction rollback (40: a
// serialization failure, a deadlock), insufficient resources (53), operator intervention (57:
// a server shutting down or restarting).
bool TransientState(std::string_view state) {
  return state.size() == 5 && (state.substr(0, 2) == "08" || state.substr(0, 2) == "40" ||
                               state.substr(0, 2) == "53" || state.substr(0, 2) == "57");
}

std::string Trim(std::string s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}

// "postgresql error 23505 (duplicate key value ...) in <context>". DbError's code is the SQLSTATE
// read as base-36 (0 when there is none, e.g. a lost connection), so equal states compare equal.
DbError PgError(pg_conn* conn, const pg_result* r, std::string_view context) {
  const char* state = r != nullptr ? PQresultErrorField(r, PG_DIAG_SQLSTATE) : nullptr;
  std::string message = r != nullptr ? PQresultErrorMessage(r) : "";
  if (message.empty() && conn != nullptr) message = PQerrorMessage(conn);
  const bool bad = conn == nullptr || PQstatus(conn) == CONNECTION_BAD;
  const std::string sqlstate = state != nullptr ? state : (bad ? "08006" : "");
  int code = 0;
  if (!sqlstate.empty()) code = static_cast<int>(std::strtol(sqlstate.c_str(), nullptr, 36));
  return DbError(code,
                 "postgresql error " + (sqlstate.empty() ? std::string("?") : sqlstate) + " (" +
                     Trim(message) + ") in " + std::string(context),
                 bad || TransientState(sqlstate));
}

}  // namespace

Result::~Result() {
  if (r_ != nullptr) PQclear(r_);
}

Result& Result::operator=(Result&& o) noexcept {
  if (this != &o) {
    if (r_ != nullptr) PQclear(r_);
    r_ = o.r_;
    o.r_ = nullptr;
  }
  return *this;
}

int Result::rows() const { return r_ != nullptr ? PQntuples(r_) : 0; }
bool Result::IsNull(int row, int col) const { return PQgetisnull(r_, row, col) != 0; }
std::string_view Result::Text(int row, int col) const {
  return std::string_view(PQgetvalue(r_, row, col),
                          static_cast<std::size_t>(PQgetlength(r_, row, col)));
}
double Result::Double(int row, int col) const {
  if (IsNull(row, col)) return std::numeric_limits<double>::quiet_NaN();
  // PostgreSQL 12+ prints a float8 in the shortest text that reads back exactly.
  return std::strtod(PQgetvalue(r_, row, col), nullptr);
}
std::int64_t Result::Int(int row, int col) const {
  if (IsNull(row, col)) return 0;
  return std::strtoll(PQgetvalue(r_, row, col), nullptr, 10);
}
bool Result::Bool(int row, int col) const {
  return !IsNull(row, col) && PQgetvalue(r_, row, col)[0] == 't';
}
std::int64_t Result::Affected() const {
  const char* n = PQcmdTuples(r_);
  return n != nullptr && *n != '\0' ? std::strtoll(n, nullptr, 10) : 0;
}

Connection::Connection(std::string conninfo) : conninfo_(std::move(conninfo)) { Connect(); }

Connection::~Connection() {
  if (conn_ != nullptr) PQfinish(conn_);
}

void Connection::Connect() {
  if (conn_ != nullptr) PQfinish(conn_);
  prepared_.clear();  // a new session has none
  conn_ = PQconnectdb(conninfo_.c_str());
  if (conn_ == nullptr || PQstatus(conn_) != CONNECTION_OK) {
    std::string message = conn_ != nullptr ? Trim(PQerrorMessage(conn_)) : "out of memory";
    // A failed connection is still an allocated PGconn: freed here, since a constructor that
    // throws runs no destructor (LeakSanitizer found it); EnsureOpen tries again.
    if (conn_ != nullptr) PQfinish(conn_);
    conn_ = nullptr;
    throw DbError(0, "postgresql: cannot connect (" + message + ")", true);
  }
}

bool Connection::EnsureOpen() {
  if (conn_ != nullptr && PQstatus(conn_) == CONNECTION_OK) return false;
  Connect();
  return true;
}

Result Connection::Exec(const std::string& sql, std::string_view context) {
  Result r(PQexec(conn_, sql.c_str()));
  const ExecStatusType st = PQresultStatus(r.get());
  if (st != PGRES_COMMAND_OK && st != PGRES_TUPLES_OK) throw PgError(conn_, r.get(), context);
  return r;
}

Result Connection::Exec(const std::string& sql, const std::vector<const char*>& params,
                        std::string_view context) {
  Result r(PQexecParams(conn_, sql.c_str(), static_cast<int>(params.size()), nullptr, params.data(),
                        nullptr, nullptr, 0));
  const ExecStatusType st = PQresultStatus(r.get());
  if (st != PGRES_COMMAND_OK && st != PGRES_TUPLES_OK) throw PgError(conn_, r.get(), context);
  return r;
}

Result Connection::ExecPrepared(const std::string& sql, const std::vector<const char*>& params,
                                std::string_view context) {
  auto it = prepared_.find(sql);
  if (it == prepared_.end()) {
    const std::string name = "rtls_" + std::to_string(prepared_.size());
    Result p(PQprepare(conn_, name.c_str(), sql.c_str(), static_cast<int>(params.size()), nullptr));
    if (PQresultStatus(p.get()) != PGRES_COMMAND_OK) throw PgError(conn_, p.get(), context);
    it = prepared_.emplace(sql, name).first;
  }
  Result r(PQexecPrepared(conn_, it->second.c_str(), static_cast<int>(params.size()), params.data(),
                          nullptr, nullptr, 0));
  const ExecStatusType st = PQresultStatus(r.get());
  if (st != PGRES_COMMAND_OK && st != PGRES_TUPLES_OK) throw PgError(conn_, r.get(), context);
  return r;
}

void Connection::CopyIn(const std::string& copy_sql, std::string_view data,
                        std::string_view context) {
  {
    Result r(PQexec(conn_, copy_sql.c_str()));
    if (PQresultStatus(r.get()) != PGRES_COPY_IN) throw PgError(conn_, r.get(), context);
  }
  // libpq buffers; sending in pieces of 1 MiB keeps its buffer small.
  constexpr std::size_t kPiece = 1 << 20;
  for (std::size_t off = 0; off < data.size(); off += kPiece) {
    const std::size_t n = std::min(kPiece, data.size() - off);
    if (PQputCopyData(conn_, data.data() + off, static_cast<int>(n)) != 1) {
      throw PgError(conn_, nullptr, context);
    }
  }
  if (PQputCopyEnd(conn_, nullptr) != 1) throw PgError(conn_, nullptr, context);
  Result r(PQgetResult(conn_));
  const ExecStatusType st = PQresultStatus(r.get());
  // Drain: COPY ends with one result, then a null.
  while (pg_result* more = PQgetResult(conn_)) PQclear(more);
  if (st != PGRES_COMMAND_OK) throw PgError(conn_, r.get(), context);
}

Transaction::Transaction(Connection& conn) : conn_(conn) { conn_.Exec("BEGIN", "begin"); }

Transaction::~Transaction() {
  if (done_) return;
  try {
    if (PQstatus(conn_.get()) == CONNECTION_OK) conn_.Exec("ROLLBACK", "rollback");
  } catch (const DbError&) {
  }
}

void Transaction::Commit() {
  conn_.Exec("COMMIT", "commit");
  done_ = true;
}

void AppendCopyText(std::string_view v, std::string* out) {
  for (const char c : v) {
    switch (c) {
      case '\\':
        out->append("\\\\");
        break;
      case '\t':
        out->append("\\t");
        break;
      case '\n':
        out->append("\\n");
        break;
      case '\r':
        out->append("\\r");
        break;
      default:
        out->push_back(c);
    }
  }
}

void AppendCopyDouble(double v, std::string* out) {
  if (std::isnan(v)) {
    out->append("NaN");
    return;
  }
  if (std::isinf(v)) {
    out->append(v > 0 ? "Infinity" : "-Infinity");
    return;
  }
  char buf[32];
  const auto res = std::to_chars(buf, buf + sizeof(buf), v);
  out->append(buf, res.ptr);
}

void AppendArrayElement(std::string_view v, std::string* out) {
  out->push_back('"');
  for (const char c : v) {
    if (c == '"' || c == '\\') out->push_back('\\');
    out->push_back(c);
  }
  out->push_back('"');
}

void AppendArrayLiteral(const std::vector<std::string>& v, std::string* out) {
  out->push_back('{');
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (i > 0) out->push_back(',');
    AppendArrayElement(v[i], out);
  }
  out->push_back('}');
}

}  // namespace rtls::db::pg
