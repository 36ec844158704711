#include "db/calibration_store.h"

#include <sqlite3.h>

#include <limits>
#include <map>
#include <mutex>

#include "db/sqlite.h"

namespace rtls::db {

using sqlite::Connection;
using sqlite::ScopedReset;
using sqlite::Statement;
using sqlite::Transaction;

struct CalibrationStore::Impl {
  Impl(const std::string& path, int busy_timeout_ms)
      : conn(path, Connection::Mode::kReadWriteCreate, busy_timeout_ms) {
    conn.Exec(
        "CREATE TABLE IF NOT EXISTS anchor_calibration ("
        " anchor TEXT PRIMARY KEY,"
        " x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL, site_bias REAL NOT NULL,"
        " weight REAL NOT NULL, mean REAL NOT NULL, m2 REAL NOT NULL,"
        " samples INTEGER NOT NULL, gated INTEGER NOT NULL,"
        " last_t REAL NOT NULL, next_history_t REAL NOT NULL);"
        "CREATE TABLE IF NOT EXISTS anchor_calibration_history ("
        " anchor TEXT NOT NULL, t REAL NOT NULL,"
        " bias REAL NOT NULL, sigma REAL NOT NULL, samples INTEGER NOT NULL,"
        " PRIMARY KEY (anchor, t)) WITHOUT ROWID;",
        "create the anchor_calibration tables");
    upsert = std::make_unique<Statement>(
        conn,
        "INSERT OR REPLACE INTO anchor_calibration (anchor, x, y, z, site_bias, weight, mean, m2,"
        " samples, gated, last_t, next_history_t) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)");
    insert_point = std::make_unique<Statement>(
        conn,
        "INSERT OR REPLACE INTO anchor_calibration_history (anchor, t, bias, sigma, samples)"
        " VALUES (?, ?, ?, ?, ?)");
    drop_older = std::make_unique<Statement>(
        conn, "DELETE FROM anchor_calibration_history WHERE anchor = ? AND t < ?");
    newest = std::make_unique<Statement>(
        conn, "SELECT MAX(t) FROM anchor_calibration_history WHERE anchor = ?");
  }

  mutable std::mutex mu;
  Connection conn;
  std::unique_ptr<Statement> upsert, insert_point, drop_older, newest;
};

CalibrationStore::CalibrationStore(const std::string& path, int busy_timeout_ms)
    : impl_(std::make_unique<Impl>(path, busy_timeout_ms)) {}

CalibrationStore::~CalibrationStore() = default;

std::vector<core::SavedAnchorCalibration> CalibrationStore::Load() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  std::vector<core::SavedAnchorCalibration> out;
  std::map<std::string, std::size_t> index;
  {
    Statement st(impl_->conn,
                 "SELECT anchor, x, y, z, site_bias, weight, mean, m2, samples, gated, last_t,"
                 " next_history_t FROM anchor_calibration ORDER BY anchor");
    while (st.Step()) {
      core::SavedAnchorCalibration s;
      s.anchor = std::string(st.ColumnText(0));
      s.x = st.ColumnDouble(1);
      s.y = st.ColumnDouble(2);
      s.z = st.ColumnDouble(3);
      s.site_bias = st.ColumnDouble(4);
      s.state.weight = st.ColumnDouble(5);
      s.state.mean = st.ColumnDouble(6);
      s.state.m2 = st.ColumnDouble(7);
      s.state.samples = static_cast<int>(st.ColumnInt(8));
      s.state.gated = static_cast<int>(st.ColumnInt(9));
      s.state.last_t = st.ColumnDouble(10);
      s.state.next_history_t = st.ColumnDouble(11);
      index[s.anchor] = out.size();
      out.push_back(std::move(s));
    }
  }
  Statement st(impl_->conn,
               "SELECT anchor, t, bias, sigma, samples FROM anchor_calibration_history"
               " ORDER BY anchor, t");
  while (st.Step()) {
    const auto it = index.find(std::string(st.ColumnText(0)));
    if (it == index.end()) continue;  // a history without its state: not restorable
    out[it->second].state.history.push_back({st.ColumnDouble(1), st.ColumnDouble(2),
                                             st.ColumnDouble(3),
                                             static_cast<int>(st.ColumnInt(4))});
  }
  return out;
}

void CalibrationStore::Save(const std::vector<core::SavedAnchorCalibration>& anchors) {
  std::lock_guard<std::mutex> lock(impl_->mu);
  Transaction tx(impl_->conn);
  for (const core::SavedAnchorCalibration& s : anchors) {
    const std::string_view id(s.anchor);
    {
      Statement& st = *impl_->upsert;
      ScopedReset reset(st);
      st.Bind(1, id);
      st.Bind(2, s.x);
      st.Bind(3, s.y);
      st.Bind(4, s.z);
      st.Bind(5, s.site_bias);
      st.Bind(6, s.state.weight);
      st.Bind(7, s.state.mean);
      st.Bind(8, s.state.m2);
      st.Bind(9, s.state.samples);
      st.Bind(10, s.state.gated);
      st.Bind(11, s.state.last_t);
      st.Bind(12, s.state.next_history_t);
      st.Step();
    }
    // The stored points of this anchor: kept where they are this history's older part (the
    // newest stored no newer than the newest here), else (a moved anchor started again) dropped.
    const std::vector<core::CalibrationPoint>& history = s.state.history;
    double stored_newest = -std::numeric_limits<double>::infinity();
    {
      Statement& st = *impl_->newest;
      ScopedReset reset(st);
      st.Bind(1, id);
      if (st.Step() && !st.ColumnIsNull(0)) stored_newest = st.ColumnDouble(0);
    }
    const bool ours = !history.empty() && stored_newest <= history.back().t;
    {
      Statement& st = *impl_->drop_older;
      ScopedReset reset(st);
      st.Bind(1, id);
      st.Bind(2, ours ? history.front().t : std::numeric_limits<double>::infinity());
      st.Step();
    }
    for (const core::CalibrationPoint& p : history) {
      if (ours && p.t <= stored_newest) continue;
      Statement& st = *impl_->insert_point;
      ScopedReset reset(st);
      st.Bind(1, id);
      st.Bind(2, p.t);
      st.Bind(3, p.bias);
      st.Bind(4, p.sigma);
      st.Bind(5, p.samples);
      st.Step();
    }
  }
  tx.Commit();
}

}  // namespace rtls::db
