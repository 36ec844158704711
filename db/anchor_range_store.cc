#include "db/anchor_range_store.h"

#include <sqlite3.h>

#include "db/sqlite.h"

namespace rtls::db {

using sqlite::Connection;
using sqlite::ScopedReset;
using sqlite::Statement;
using sqlite::Transaction;

struct AnchorRangeStore::Impl {
  Impl(const std::string& path, int busy_timeout_ms)
      : conn(path, Connection::Mode::kReadWriteCreate, busy_timeout_ms) {
    conn.Exec(
        "CREATE TABLE IF NOT EXISTS anchor_ranges ("
        " id INTEGER PRIMARY KEY,"
        " src TEXT NOT NULL, dst TEXT NOT NULL,"
        " t REAL NOT NULL, d REAL NOT NULL, recv REAL NOT NULL);"
        "CREATE INDEX IF NOT EXISTS anchor_ranges_t ON anchor_ranges (t);",
        "create the anchor_ranges table");
    insert = std::make_unique<Statement>(
        conn, "INSERT INTO anchor_ranges (src, dst, t, d, recv) VALUES (?, ?, ?, ?, ?)");
  }

  mutable std::mutex mu;
  Connection conn;
  std::unique_ptr<Statement> insert;
};

AnchorRangeStore::AnchorRangeStore(const std::string& path, int busy_timeout_ms)
    : impl_(std::make_unique<Impl>(path, busy_timeout_ms)) {}

AnchorRangeStore::~AnchorRangeStore() = default;

void AnchorRangeStore::Append(const std::vector<core::AnchorRangeReport>& reports, double recv) {
  std::lock_guard<std::mutex> lock(impl_->mu);
  Transaction tx(impl_->conn);
  Statement& st = *impl_->insert;
  for (const core::AnchorRangeReport& r : reports) {
    for (const core::Range& x : r.ranges) {
      ScopedReset reset(st);
      st.Bind(1, std::string_view(r.anchor));
      st.Bind(2, std::string_view(x.anchor));
      st.Bind(3, r.t);
      st.Bind(4, x.d);
      st.Bind(5, recv);
      st.Step();
    }
  }
  tx.Commit();
}

std::vector<StoredAnchorRange> AnchorRangeStore::Load(double since, std::size_t limit) const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  Statement st(impl_->conn,
               "SELECT src, dst, t, d FROM anchor_ranges WHERE t >= ? ORDER BY t, id LIMIT ?");
  st.Bind(1, since);
  st.Bind(2, static_cast<std::int64_t>(limit));
  std::vector<StoredAnchorRange> out;
  while (st.Step()) {
    out.push_back({std::string(st.ColumnText(0)), std::string(st.ColumnText(1)), st.ColumnDouble(2),
                   st.ColumnDouble(3)});
  }
  return out;
}

std::int64_t AnchorRangeStore::Count() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->conn.QueryInt("SELECT COUNT(*) FROM anchor_ranges", "count anchor ranges");
}

}  // namespace rtls::db
