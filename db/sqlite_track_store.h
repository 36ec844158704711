// SqliteTrackStore: the embedded default TrackStore, over one SQLite file (WAL). Its parts are
// internal to db/ (sqlite_read_pool, sqlite_tails, sqlite_chunks, sqlite_write_path,
// sqlite_checkpointer); this header only names the class and its options.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "db/track_store.h"

namespace rtls::db {

struct SqliteOptions {
  bool read_only = false;      // open for queries only; writes then fail with SQLITE_READONLY
  int busy_timeout_ms = 5000;  // how long a statement waits on a lock before SQLITE_BUSY
  bool quick_check = true;     // PRAGMA quick_check when opening an existing file
  int read_connections = 4;    // pool size; more concurrent readers wait for a free one
  // Page cache per connection. The writer's working set is small (appends to the log and chunk
  // tables, the (tag, t0) index: ~30 bytes a tag), and reads go through the memory map, so 4 MiB
  // holds it; a larger cache only fills with pages written once (16 MiB took minutes to fill and
  // showed as heap growth in the soak).
  std::int64_t cache_kib = 4096;
  // Memory-mapped reads of the file (0: off): saves a pread and a copy per page on big scans.
  std::int64_t mmap_bytes = std::int64_t{256} << 20;
  // A tag's fixes are kept as one row (a chunk) of up to this many, sealed when it is full or its
  // oldest fix has waited chunk_max_age_s; until then they are in the write-ahead log (replayed at
  // open) and in memory (a few kB a tag). Larger chunks: fewer, larger rows and more memory.
  int chunk_fixes = 32;
  double chunk_max_age_s = 10.0;
  // WAL checkpoints (the WAL's pages copied into the file, then fsync) run on a thread of their
  // own once the WAL holds this many pages, so a commit never waits for one: in the writing
  // thread (SQLite's auto-checkpoint) they made one commit in ~40 take 120-260 ms on this VM and
  // rows late past the flush interval. The last round, a few pages, holds the writer so that the
  // checkpoint completes and the WAL restarts from its start (else it grows for ever). 0: SQLite's
  // auto-checkpoint of 1000 pages in the writing thread.
  int checkpoint_pages = 1000;
};

// SQLite, WAL journal, synchronous=NORMAL (a committed transaction survives a process crash; the
// last ones may be lost on power loss). Creates the file and schema when absent and runs
// migrations at open. One write connection (guarded by a mutex) and a pool of read connections.
// Fixes are stored in chunks of one tag's consecutive fixes as their contract JSON text (a track
// answer or an NDJSON export copies it); Track() and ScanTracks() parse it back, so a Fix read has
// the covariance the contract has (xx, xy, yy, and zz from v1.1's sigma_z) and zeros for the rest.
// A store opened read-only sees the fixes of the log as they were at its open.
class SqliteTrackStore final : public TrackStore {
 public:
  // Opens or creates `path` (":memory:" is refused: readers need a shared file). Throws DbError,
  // also when quick_check finds corruption or the file's schema is newer than this build's.
  explicit SqliteTrackStore(const std::string& path, SqliteOptions options = {});
  ~SqliteTrackStore() override;
  SqliteTrackStore(const SqliteTrackStore&) = delete;
  SqliteTrackStore& operator=(const SqliteTrackStore&) = delete;

  using TrackStore::Write;
  void Write(const WriteBatch* batches, std::size_t count) override;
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
  StoreStats Stats() const override;

  // Seals every open chunk (also done by the destructor of a writable store). For tests and tools.
  void SealAll();

  const std::string& path() const;
  // Copies the WAL into the database file and truncates it (PRAGMA wal_checkpoint(TRUNCATE)) on
  // the write connection; waits for readers for up to busy_timeout_ms. For tests and benchmarks.
  void Checkpoint();
  // The schema version this build writes, and the file's (equal after a successful open).
  static int CurrentSchemaVersion();
  int SchemaVersion();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rtls::db
