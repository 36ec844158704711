// The tails of SqliteTrackStore (internal to db/): per tag, the fixes not sealed into a chunk yet,
// as binary records (db/track_chunk.h). The write path changes them under `mu` after each commit;
// readers copy what they need under it.
#pragma once

#include <cstdint>
#include <mutex>
#include <string>
#include <string_view>
#include <unordered_map>
#include <utility>
#include <vector>

#include "db/sqlite_store_common.h"
#include "db/track_store.h"

namespace rtls::db::sqlite_store {

// A fix of a tail as a reader copies it.
struct TailEntry {
  double t;
  std::string record;
};

// One tag's tail: its records in one string behind (t, end) pairs: about 100 bytes a fix, two
// allocations a tag.
struct Tail {
  std::string records;
  std::vector<std::pair<double, std::uint32_t>> index;  // ordered by t, no repeated t
  std::int64_t first_log = 0;                           // the log row that holds its oldest entry
  Clock::time_point opened;
  std::uint64_t generation = 0;  // tells a reopened tail from the one open_order names
  int seal_at = 0;               // sealed once it holds this many fixes

  std::size_t size() const { return index.size(); }
  bool empty() const { return index.empty(); }
  double front_t() const { return index.front().first; }
  double back_t() const { return index.back().first; }
  double t(std::size_t i) const { return index[i].first; }
  std::string_view record(std::size_t i) const {
    const std::uint32_t begin = i == 0 ? 0 : index[i - 1].second;
    return std::string_view(records).substr(begin, index[i].second - begin);
  }
  // Appends in order of t; out of order (rare: a late fix inside the tail's span) or at a time
  // already held (it replaces that entry) rebuilds the string.
  void Insert(double t, std::string_view record);
};

struct Tails {
  // A copy of the tail's entries with from <= t <= to, and the tail's first t (infinity when the
  // tag has no tail): chunks are read below it.
  std::vector<TailEntry> Copy(const std::string& tag, double from, double to,
                              double* tail_first) const;
  // A tags row widened by what the tag's tail holds (the row has the span up to the last seal).
  void Overlay(TagRecord* tag) const;
  void OverlayLocked(TagRecord* tag) const;  // under mu
  // The tag's latest tail fix into *fix; false when it has no tail.
  bool Latest(const std::string& tag, core::Fix* fix) const;
  // Fixes held in all tails.
  std::int64_t Count() const;

  mutable std::mutex mu;
  std::unordered_map<std::string, Tail> map;  // node pointers are stable (the writer keeps some)
};

}  // namespace rtls::db::sqlite_store
