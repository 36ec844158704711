// The engine's online calibration (core/online_calibration.h) kept across restarts: two small
// tables in the server's SQLite file, `anchor_calibration` (each anchor's state, with the position
// and site bias it was learnt for) and `anchor_calibration_history` (its history points), on a
// connection of its own (WAL lets it share the file). Each Save is one transaction, so a crash
// leaves the previous save or this one, never a mix; it writes each anchor's state and only the
// history points newer than those stored, and drops the stored points older than the anchor's
// oldest (the history is bounded by calibration.history_len). Thread safe (one mutex).
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "core/online_calibration.h"

namespace rtls::db {

class CalibrationStore {
 public:
  // Opens (creating the tables where missing) `path`; ":memory:" keeps them in memory. Throws
  // DbError when the file cannot be opened.
  explicit CalibrationStore(const std::string& path, int busy_timeout_ms = 5000);
  ~CalibrationStore();
  CalibrationStore(const CalibrationStore&) = delete;
  CalibrationStore& operator=(const CalibrationStore&) = delete;

  // Every anchor's saved state with its history (oldest first), by anchor id. Throws DbError.
  std::vector<core::SavedAnchorCalibration> Load() const;
  // Stores `anchors` (others stored before are kept). Throws DbError.
  void Save(const std::vector<core::SavedAnchorCalibration>& anchors);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rtls::db
