// PgTrackStore: the TrackStore over PostgreSQL (15+), the shared store of a multi-node site.
// Fixes are stored as chunks (docs/postgresql.md has the schema): a row holds one tag's
// consecutive fixes (at most 60 s of them, within one UTC day) as their Fix JSON texts, so that a
// track answer or an NDJSON export copies stored text and a tag's hour is a few hundred rows read
// by the (tag, t1) key; a view, `fixes`, gives SQL users a row a fix. The chunk table is
// partitioned by range of t with one partition a UTC day (created ahead as fixes need them;
// retention drops whole partitions). A Write COPYs its chunks in one transaction; stored chunks it
// overlaps (a redelivery, late fixes) are merged with it on (tag, t): a redelivered fix is stored
// once, a later fix of the same (tag, t) replaces it (as in SqliteTrackStore).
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
  int chunk_fixes = 256;      // fixes a chunk holds at most
  // A Write merges a tag's fixes into the tag's last chunk when that has fewer fixes than this
  // (and the merge stays within 60 s): a writer that gets a few fixes of a tag at a time still
  // makes chunks of about this many. 0: never (a chunk per tag and Write).
  int merge_below = 32;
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
