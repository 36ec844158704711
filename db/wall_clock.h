#pragma once
// The wall clock as the contract's timestamps are written: seconds since the Unix epoch, as a
// double (CONTRACT.md section 2, `t`). One definition for every layer that stamps or bounds a time
// against the receive clock (ingest's future limit, the store's write times, zones' `live` window).

#include <chrono>

namespace rtls::db {

inline double WallClockNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

}  // namespace rtls::db
