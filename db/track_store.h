// Storage of fixes, tags and items behind a small interface (STYLE.md: the track-store seam).
// Implementations: SqliteTrackStore (db/sqlite_track_store.h), the embedded default, and
// PgTrackStore (db/pg_track_store.h); db/open_track_store.h opens either from a --store URI.
// Times are seconds since the UNIX epoch (measurement time `t`, the server's receive time
// `recv_t`); positions are site-frame metres.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/fix.h"
#include "core/types.h"
#include "db/error.h"

namespace rtls::db {

struct TagRecord {
  std::string id;
  std::string kind = "unknown";  // core::TagKindName words: agv, item, person, reference, unknown
  double first_seen = 0.0;       // t of the tag's first stored fix (0 when it has none yet)
  double last_seen = 0.0;        // t of its latest stored fix
};

// A static item's latest estimate (CONTRACT.md `item`), one row per tag, replaced on each update.
struct ItemRecord {
  std::string tag;
  core::Vec3 pos = core::Vec3::Zero();
  double sigma = 0.0;             // m, horizontal 1-sigma
  double since = 0.0;             // s, start of the current dwell
  std::string shelf;              // "" when none
  std::string zone;               // "" when none
  double updated = 0.0;           // s, when this estimate was made
  std::string state = "at_rest";  // CONTRACT v1.1: "settling" | "at_rest" | "moving"
  std::optional<int> level;       // shelf level index (none: no shelf, or it lists no levels)
};

// One anchor report as received (only stored when the server enables raw reports).
struct RawReport {
  double recv_t = 0.0;
  std::string tag;
  double t = 0.0;
  std::string type;  // "ranges", "twr", "tdoa"
  std::string body;  // the report's JSON text
};

// What one transaction writes. A fix whose (tag, t) is already stored replaces it (a later fix of
// the same time wins, e.g. the filtered one over the raw one). Tags of the fixes are created with
// kind "unknown" where absent and their first/last_seen widened; `tags` sets kinds explicitly.
struct WriteBatch {
  std::vector<core::Fix> fixes;
  double recv_t = 0.0;  // receive time of the fixes; 0: the writer stamps its own wall clock
  std::vector<TagRecord> tags;    // kind upserts; first/last_seen of these are ignored
  std::vector<ItemRecord> items;  // upserts by tag
  std::vector<RawReport> raw;
  std::size_t rows() const { return fixes.size() + tags.size() + items.size() + raw.size(); }
};

struct TrackPage {
  std::vector<core::Fix> points;  // ordered by t
  std::optional<double> next;     // pass as `from` to continue; none when the range is exhausted
};

// What AppendTrackPoints wrote: the number of fixes and where the next page starts.
struct TrackJsonPage {
  std::size_t points = 0;
  std::optional<double> next;  // as TrackPage::next
};

// What a store says of itself on /metrics (zeros where it has nothing to say).
struct StoreStats {
  std::int64_t checkpoints = 0;        // WAL checkpoint rounds run
  std::int64_t checkpoint_errors = 0;  // rounds that failed (retried at the next trigger)
  double checkpoint_last_ms = 0.0;     // duration of the last checkpoint (all its rounds)
  double checkpoint_max_ms = 0.0;
  double writer_held_max_ms = 0.0;       // longest a write waited for a checkpoint's last round
  std::int64_t wal_pages = 0;            // the WAL's length after the last commit, pages
  std::int64_t sqlite_memory_bytes = 0;  // SQLite's heap in this process (page caches, statements)
};

// Visitor of a scan: return false to stop. The Fix is reused between calls (copy what you keep).
using FixVisitor = std::function<bool(const core::Fix& fix)>;
// Visitor of a scan of JSON texts (one Fix object each, no newline); valid during the call only.
using FixJsonVisitor = std::function<bool(std::string_view json)>;

// Thread safety of every implementation: the write methods (Write, DeleteOlderThan) are called by
// one thread at a time (the TrackWriter's); the read methods may be called from any number of
// threads concurrently with the writer and with each other. Every method throws DbError.
class TrackStore {
 public:
  virtual ~TrackStore() = default;

  // Writes the `count` batches in one transaction: all of them or (on error, thrown) none.
  virtual void Write(const WriteBatch* batches, std::size_t count) = 0;
  void Write(const WriteBatch& batch) { Write(&batch, 1); }
  // Deletes at most `max_rows` fixes (and raw reports) with t < `cutoff`, in one short
  // transaction; returns how many it deleted (< max_rows: nothing older is left).
  virtual std::int64_t DeleteOlderThan(double cutoff, std::int64_t max_rows) = 0;

  // Fixes of `tag` with from <= t <= to, ordered by t, at most `limit` (>= 1).
  virtual TrackPage Track(const std::string& tag, double from, double to, int limit) = 0;
  // The same rows as Track(), appended to `out` as the contract's Fix JSON objects (core's
  // AppendFixJson, byte for byte) separated by commas, without brackets. The default encodes
  // Track()'s Fix values; SqliteTrackStore copies the text it stored with each row.
  virtual TrackJsonPage AppendTrackPoints(const std::string& tag, double from, double to, int limit,
                                          std::string* out);
  // Every known tag, ordered by id.
  virtual std::vector<TagRecord> Tags() = 0;
  virtual std::optional<TagRecord> Tag(const std::string& id) = 0;
  // Every item estimate, ordered by tag.
  virtual std::vector<ItemRecord> Items() = 0;
  virtual std::optional<ItemRecord> Item(const std::string& tag) = 0;
  // The latest stored fix of every tag that has one, ordered by tag (restart recovery).
  virtual std::vector<core::Fix> LatestFixes() = 0;
  // Visits the fixes of `tags` (every tag when empty) with from <= t <= to, ordered by tag then t,
  // one row at a time (nothing is loaded whole; SQLite reads pages of 4096 rows and holds no
  // connection while the visitor runs). Returns the number visited; stops early when the visitor
  // returns false. Rows written during a scan may or may not be seen.
  virtual std::int64_t ScanTracks(const std::vector<std::string>& tags, double from, double to,
                                  const FixVisitor& visit) = 0;
  // The same rows as ScanTracks, as the contract's Fix JSON text (core's AppendFixJson). The
  // default encodes ScanTracks' Fix values; SqliteTrackStore hands on the text stored with each
  // row.
  virtual std::int64_t ScanTrackJson(const std::vector<std::string>& tags, double from, double to,
                                     const FixJsonVisitor& visit);
  // Number of stored fixes (a count(*): for tests and metrics, not for a hot path).
  virtual std::int64_t CountFixes() = 0;
  // Counters and gauges for /metrics; any thread.
  virtual StoreStats Stats() const { return {}; }
};

}  // namespace rtls::db
