// PgTrackStore: the TrackStore over PostgreSQL (15+), the shared store of a multi-node site.
// Fixes are a plain SQL table users can query (docs/postgresql.md has the schema): one row a fix,
// a column a contract Fix field plus the fix's JSON text (a track answer or an NDJSON export copies
// it; a Fix is read back from it, as SqliteTrackStore reads its texts), primary key (tag, t),
// partitioned by range of t with one partition a UTC day (created ahead as fixes need them;
// retention drops whole partitions). A Write COPYs its fixes into a
// staging table and upserts them on (tag, t) in one transaction: a redelivered fix is stored once,
// a later fix of the same (tag, t) replaces it (as in SqliteTrackStore).
// libpq stays private to db/: this header only forward-declares.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "db/track_store.h"

namespace rtls::db {

struct PgOptions {
  int read_connections = 4;   // pool size; more concurrent readers wait for a free one
  int partitions_ahead = 1;   // days after the newest fix's day created in advance
  int scan_page_rows = 4096;  // rows a scan reads at a time (no connection held while visiting)
  // A Write COPYs straight into the table and takes the staging upsert only when a row is stored
  // already; false: always the staging upsert (for comparison).
  bool direct_copy = true;
};

// Thread safety as TrackStore's: one writer (its own connection), readers from a pool. A lost
// connection is reopened at the next call (that call throws a transient DbError when it cannot).
class PgTrackStore final : public TrackStore {
 public:
  // `conninfo`: a postgresql:// URI (or libpq key=value string). Connects, creates the schema
  // when absent and checks its version. Throws DbError.
  explicit PgTrackStore(const std::string& conninfo, PgOptions options = {});
  ~PgTrackStore() override;
  PgTrackStore(const PgTrackStore&) = delete;
  PgTrackStore& operator=(const PgTrackStore&) = delete;

  using TrackStore::Write;
  void Write(const WriteBatch* batches, std::size_t count) override;
  // Drops whole day partitions older than `cutoff` (each counts its rows), then deletes at most
  // `max_rows` older fixes of the partition across it, and old raw reports.
  std::int64_t DeleteOlderThan(double cutoff, std::int64_t max_rows) override;
  TrackPage Track(const std::string& tag, double from, double to, int limit) override;
  TrackJsonPage AppendTrackPoints(const std::string& tag, double from, double to, int limit,
                                  std::string* out) override;
  std::vector<TagRecord> Tags() override;
  std::optional<TagRecord> Tag(const std::string& id) override;
  std::vector<ItemRecord> Items() override;
  std::optional<ItemRecord> Item(const std::string& tag) override;
  std::vector<core::Fix> LatestFixes() override;
  std::int64_t ScanTracks(const std::vector<std::string>& tags, double from, double to,
                          const FixVisitor& visit) override;
  std::int64_t ScanTrackJson(const std::vector<std::string>& tags, double from, double to,
                             const FixJsonVisitor& visit) override;
  std::int64_t CountFixes() override;

  // The fixes table's partitions, by name ("fixes_20261219"), ordered. For tests and tools.
  std::vector<std::string> Partitions();
  static int CurrentSchemaVersion();

 private:
  // The transaction of a Write whose COPY rows are ready (under the write mutex).
  void WriteLocked(const WriteBatch* batches, std::size_t count);
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rtls::db
