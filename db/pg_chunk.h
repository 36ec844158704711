// A PostgreSQL store chunk's columns as PgTrackStore reads them back (internal to db/; schema 2,
// db/pg_track_store.cc): `ts` a float8[] of the fixes' times in text form ("{1.5,1.6}"), `ends` an
// int[] of where each fix's text ends in `json`, and `json` the texts joined by ','. Parse checks
// that they agree (as many times as ends, times increasing, ends increasing, the last at the
// end of `json`, a ',' between texts) and returns false otherwise: a malformed row is an error,
// never a read out of bounds.
#pragma once

#include <cstdint>
#include <string_view>
#include <vector>

namespace rtls::db::pg {

class StoredChunk {
 public:
  // Views into the column texts, which must outlive this (until the next Parse).
  bool Parse(std::string_view ts, std::string_view ends, std::string_view json);
  std::size_t size() const { return ts_.size(); }
  double t(std::size_t i) const { return ts_[i]; }
  std::string_view text(std::size_t i) const;

 private:
  std::string_view json_;
  std::vector<double> ts_;
  std::vector<std::uint32_t> ends_;
};

}  // namespace rtls::db::pg
