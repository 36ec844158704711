// The one error type of db/: a storage failure with the backend's code and message.
#pragma once

#include <stdexcept>
#include <string>

namespace rtls::db {

// Thrown by every db/ call that touches storage (open, write, query, export).
// `code()` is the backend's code (for SQLite the extended result code, e.g. 13 SQLITE_FULL,
// 8 SQLITE_READONLY, 5 SQLITE_BUSY); `what()` reads like
// "sqlite error 8 (attempt to write a readonly database) in insert fix".
class DbError : public std::runtime_error {
 public:
  DbError(int code, const std::string& message, bool transient = false)
      : std::runtime_error(message), code_(code), transient_(transient) {}
  int code() const { return code_; }
  // True for conditions that may clear by themselves (busy, locked): worth retrying soon.
  bool transient() const { return transient_; }

 private:
  int code_;
  bool transient_;
};

}  // namespace rtls::db
