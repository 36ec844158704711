#include "db/schema.h"

#include <string>

#include "core/fix_json.h"
#include "db/track_chunk.h"

namespace rtls::db::schema {
namespace {

// Step n takes a file from version n - 1 to n.
//
// v1: tracks keyed (tag, t) WITHOUT ROWID, so one tag's time range is one B-tree range (5 ms for an
//     hour of 10 Hz, against 139 ms for a rowid table with an index, measured on this machine),
//     with the contract's horizontal covariance; tags; items.
// v2: the rest of the 3D covariance (a Fix round-trips exactly); raw_reports, off unless the server
//     enables it, indexed by recv_t for retention.
// v3: the Fix's contract JSON text, written once with the row, so a track or NDJSON export is a
//     copy of stored text instead of ~10 shortest round-trip number conversions per fix at every
//     read (36 000 fixes: 35 ms CPU down to a few ms). NULL in rows written before v3; readers then
//     encode from the columns.
// v4: fixes in chunks: one row holds up to a few dozen consecutive fixes of one tag as their JSON
//     texts behind a small index (db/track_chunk.h), in a rowid table (appends are sequential) with
//     a (tag, t0) index; fixes not yet sealed into a chunk are in track_log, one row of binary
//     records per transaction, replayed into memory at open. A row per fix keyed (tag, t) made
//     every commit touch one B-tree leaf per tag (10 000 tags: ~40 000 stored fixes/s on this
//     machine, the writer thread saturated); a chunk per tag per few seconds makes writes nearly
//     sequential, and a track answer is a copy of stored text. The v3 rows are converted by
//     ConvertV3Tracks and the tracks table dropped (raw_reports, tags, items stay as they were).
// v5: an item's state and level (contract v1.1) in its items row; rows written before read as
//     at_rest with no level (what the server showed for them before).
// Value columns are nullable: SQLite stores a bound NaN as NULL, and a NaN must not fail a batch.
constexpr const char* kSteps[] = {
    nullptr,
    R"sql(
CREATE TABLE schema_version (version INTEGER NOT NULL);
INSERT INTO schema_version (version) VALUES (0);
CREATE TABLE tracks (
  tag TEXT NOT NULL,
  t REAL NOT NULL,
  x REAL, y REAL, z REAL,
  cov_xx REAL, cov_xy REAL, cov_yy REAL,
  zone TEXT,
  anchors INTEGER NOT NULL DEFAULT 0,
  rejected TEXT NOT NULL DEFAULT '',
  residual REAL,
  source TEXT NOT NULL DEFAULT 'ranges',
  filtered INTEGER NOT NULL DEFAULT 0,
  recv_t REAL,
  PRIMARY KEY (tag, t)
) WITHOUT ROWID;
CREATE TABLE tags (
  id TEXT PRIMARY KEY NOT NULL,
  kind TEXT NOT NULL DEFAULT 'unknown',
  first_seen REAL,
  last_seen REAL
) WITHOUT ROWID;
CREATE TABLE items (
  tag TEXT PRIMARY KEY NOT NULL,
  x REAL, y REAL, z REAL,
  sigma REAL,
  since REAL,
  shelf TEXT,
  zone TEXT,
  updated REAL
) WITHOUT ROWID;
)sql",
    R"sql(
ALTER TABLE tracks ADD COLUMN cov_xz REAL DEFAULT 0;
ALTER TABLE tracks ADD COLUMN cov_yz REAL DEFAULT 0;
ALTER TABLE tracks ADD COLUMN cov_zz REAL DEFAULT 0;
CREATE TABLE raw_reports (
  id INTEGER PRIMARY KEY,
  recv_t REAL NOT NULL,
  tag TEXT NOT NULL,
  t REAL NOT NULL,
  type TEXT NOT NULL,
  body TEXT NOT NULL
);
CREATE INDEX raw_reports_recv_t ON raw_reports (recv_t);
)sql",
    R"sql(
ALTER TABLE tracks ADD COLUMN json TEXT;
)sql",
    R"sql(
CREATE TABLE track_chunks (
  id INTEGER PRIMARY KEY,
  tag TEXT NOT NULL,
  t0 REAL NOT NULL,
  t1 REAL NOT NULL,
  n INTEGER NOT NULL,
  data BLOB NOT NULL
);
CREATE UNIQUE INDEX track_chunks_tag_t0 ON track_chunks (tag, t0);
CREATE INDEX track_chunks_t1 ON track_chunks (t1);
CREATE TABLE track_log (
  id INTEGER PRIMARY KEY,
  data BLOB NOT NULL
);
)sql",
    R"sql(
ALTER TABLE items ADD COLUMN state TEXT;
ALTER TABLE items ADD COLUMN level INTEGER;
)sql",
};
static_assert(sizeof(kSteps) / sizeof(kSteps[0]) == kCurrentVersion + 1, "one step per version");

// v3 -> v4: every tracks row into chunks of at most kMigrationChunk fixes, then the table dropped.
// Rows with stored JSON keep it; the others are encoded from their columns.
void ConvertV3Tracks(sqlite::Connection& conn) {
  constexpr std::size_t kMigrationChunk = 64;
  sqlite::Statement read(conn,
                         "SELECT tag, t, x, y, z, cov_xx, cov_xy, cov_yy, zone, anchors, rejected, "
                         "residual, source, filtered, json FROM tracks ORDER BY tag, t");
  sqlite::Statement insert(
      conn, "INSERT INTO track_chunks (tag, t0, t1, n, data) VALUES (?1, ?2, ?3, ?4, ?5)");
  chunk::Builder builder;
  std::string tag;
  std::string json;
  core::Fix fix;
  const auto flush = [&] {
    if (builder.size() == 0) return;
    sqlite::ScopedReset reset(insert);
    insert.Bind(1, std::string_view(tag));
    insert.Bind(2, builder.first_t());
    insert.Bind(3, builder.last_t());
    insert.Bind(4, static_cast<std::int64_t>(builder.size()));
    insert.BindBlob(5, builder.Finish());
    insert.Step();
    builder.Clear();
  };
  sqlite::ScopedReset reset(read);
  while (read.Step()) {
    if (read.ColumnText(0) != tag || builder.size() == kMigrationChunk) {
      flush();
      tag = std::string(read.ColumnText(0));
    }
    json.clear();
    if (!read.ColumnIsNull(14)) {
      json = std::string(read.ColumnText(14));
    } else {
      fix.tag = tag;
      fix.t = read.ColumnDouble(1);
      fix.pos = core::Vec3(read.ColumnDouble(2), read.ColumnDouble(3), read.ColumnDouble(4));
      fix.cov << read.ColumnDouble(5), read.ColumnDouble(6), 0, read.ColumnDouble(6),
          read.ColumnDouble(7), 0, 0, 0, 0;
      fix.zone = std::string(read.ColumnText(8));
      fix.anchors = static_cast<int>(read.ColumnInt(9));
      fix.rejected.clear();
      std::string_view rejected = read.ColumnText(10);
      while (!rejected.empty()) {
        const std::size_t comma = rejected.find(',');
        fix.rejected.emplace_back(rejected.substr(0, comma));
        if (comma == std::string_view::npos) break;
        rejected.remove_prefix(comma + 1);
      }
      fix.residual = read.ColumnDouble(11);
      const std::string_view source = read.ColumnText(12);
      fix.source = source == "twr"        ? core::FixSource::kTwr
                   : source == "tdoa"     ? core::FixSource::kTdoa
                   : source == "position" ? core::FixSource::kPosition
                                          : core::FixSource::kRanges;
      fix.filtered = read.ColumnInt(13) != 0;
      core::AppendFixJson(fix, &json);
    }
    builder.Add(read.ColumnDouble(1), json);
  }
  flush();
  conn.Exec(
      "INSERT OR IGNORE INTO tags (id, kind, first_seen, last_seen) "
      "SELECT tag, 'unknown', min(t0), max(t1) FROM track_chunks GROUP BY tag",
      "tags of the converted tracks");
  conn.Exec("DROP TABLE tracks", "drop the v3 tracks table");
}

// C++ work of a step, run after its SQL in the same transaction (nullptr: none).
using StepFunction = void (*)(sqlite::Connection&);
constexpr StepFunction kStepFunctions[] = {nullptr, nullptr,         nullptr,
                                           nullptr, ConvertV3Tracks, nullptr};
static_assert(sizeof(kStepFunctions) / sizeof(kStepFunctions[0]) == kCurrentVersion + 1,
              "one entry per version");

}  // namespace

int ReadVersion(sqlite::Connection& conn) {
  const std::int64_t has_table = conn.QueryInt(
      "SELECT count(*) FROM sqlite_schema WHERE type = 'table' AND name = 'schema_version'",
      "read schema version");
  if (has_table == 0) return 0;
  return static_cast<int>(
      conn.QueryInt("SELECT max(version) FROM schema_version", "read schema version"));
}

void MigrateTo(sqlite::Connection& conn, int target) {
  int version = ReadVersion(conn);
  if (version > target) {
    throw DbError(0, "database schema version " + std::to_string(version) +
                         " is newer than this build's " + std::to_string(target));
  }
  if (version == target) return;
  if (conn.ReadOnly()) {
    throw DbError(8, "database schema version " + std::to_string(version) + " needs migration to " +
                         std::to_string(target) + " but the database is open read-only");
  }
  while (version < target) {
    // IMMEDIATE: a second process opening the same file at once waits here, then sees the new
    // version and skips the step.
    sqlite::Transaction tx(conn, sqlite::Transaction::Kind::kImmediate);
    const int now = ReadVersion(conn);
    if (now > version) {
      version = now;
      continue;
    }
    const int next = version + 1;
    conn.Exec(kSteps[next], "migration to schema version " + std::to_string(next));
    if (kStepFunctions[next] != nullptr) kStepFunctions[next](conn);
    conn.Exec(("UPDATE schema_version SET version = " + std::to_string(next)).c_str(),
              "record schema version");
    tx.Commit();
    version = next;
  }
}

}  // namespace rtls::db::schema
