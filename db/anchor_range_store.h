// Anchor-to-anchor ranges (`anchor_ranges` reports, CONTRACT.md v1.1 section 2) kept for the
// anchors' self-survey: one small table `anchor_ranges` in the server's SQLite file, on a
// connection of its own (beside the track store's, WAL lets them share the file). Each Append is
// one transaction: once it returns the ranges survive a crash. A few rows a second at most
// (commissioning), so no batching thread. Thread safe (one mutex).
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "core/measurement.h"

namespace rtls::db {

struct StoredAnchorRange {
  std::string from;  // the anchor that measured
  std::string to;
  double t = 0.0;  // measurement time, s
  double d = 0.0;  // m
};

class AnchorRangeStore {
 public:
  // Opens (creating the table where missing) `path`; ":memory:" keeps them in memory. Throws
  // DbError when the file cannot be opened.
  explicit AnchorRangeStore(const std::string& path, int busy_timeout_ms = 5000);
  ~AnchorRangeStore();
  AnchorRangeStore(const AnchorRangeStore&) = delete;
  AnchorRangeStore& operator=(const AnchorRangeStore&) = delete;

  // Stores every range of `reports` in one transaction; `recv` is the receive time. Throws DbError.
  void Append(const std::vector<core::AnchorRangeReport>& reports, double recv);
  // Ranges with t >= since, oldest first, at most `limit`.
  std::vector<StoredAnchorRange> Load(double since = 0.0, std::size_t limit = 2000000) const;
  std::int64_t Count() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rtls::db
