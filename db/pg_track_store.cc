// PgTrackStore: one write connection (the writer thread's) with a session staging table, and a
// pool of read connections. Schema v1 (created at the first open; docs/postgresql.md):
//   fixes(tag, t, x, y, z, cov_xx, cov_xy, cov_yy, zone, anchors, rejected text[], residual,
//         source, filtered, json) PRIMARY KEY (tag, t), PARTITION BY RANGE (t): fixes_YYYYMMDD,
//         one a UTC day [day * 86400, (day + 1) * 86400)
//   tags(id, kind, first_seen, last_seen), items(tag, ...), raw_reports(id, recv_t, ...)
//   rtls_meta(key, value): schema_version
// Text columns are COLLATE "C" so that ORDER BY is byte order, as SQLite's and std::sort's.
#include "db/pg_track_store.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <unordered_map>
#include <utility>

#include "core/fix_json.h"
#include "db/connection_pool.h"
#include "db/pg.h"
#include "db/track_chunk.h"

namespace rtls::db {
namespace {

constexpr int kSchemaVersion = 1;
// SQLSTATE 23505 unique_violation as DbError codes it (base 36, db/pg.cc).
const int kUniqueViolation = static_cast<int>(std::strtol("23505", nullptr, 36));
constexpr double kDay = 86400.0;
// Partitions are named for years 1..9999; a fix outside them is not stored (as a non-finite t).
constexpr std::int64_t kMinDay = -719162;  // 0001-01-01
constexpr std::int64_t kMaxDay = 2932896;  // 9999-12-31

constexpr const char* kSchema = R"sql(
SET LOCAL client_min_messages = warning;
SELECT pg_advisory_xact_lock(7263512);  -- nodes starting together create it once
CREATE TABLE IF NOT EXISTS rtls_meta (key text PRIMARY KEY, value text NOT NULL);
CREATE TABLE IF NOT EXISTS fixes (
  tag text COLLATE "C" NOT NULL,
  t double precision NOT NULL,
  x double precision, y double precision, z double precision,
  cov_xx double precision, cov_xy double precision, cov_yy double precision,
  zone text COLLATE "C",
  anchors integer NOT NULL,
  rejected text[] NOT NULL,
  residual double precision,
  source text NOT NULL,
  filtered boolean NOT NULL,
  json text NOT NULL,
  PRIMARY KEY (tag, t)
) PARTITION BY RANGE (t);
CREATE TABLE IF NOT EXISTS tags (
  id text COLLATE "C" PRIMARY KEY,
  kind text NOT NULL DEFAULT 'unknown',
  first_seen double precision,
  last_seen double precision);
CREATE TABLE IF NOT EXISTS items (
  tag text COLLATE "C" PRIMARY KEY,
  x double precision NOT NULL, y double precision NOT NULL, z double precision NOT NULL,
  sigma double precision NOT NULL, since double precision NOT NULL,
  shelf text, zone text, updated double precision NOT NULL);
ALTER TABLE items ADD COLUMN IF NOT EXISTS state text;
ALTER TABLE items ADD COLUMN IF NOT EXISTS level integer;
CREATE TABLE IF NOT EXISTS raw_reports (
  id bigserial PRIMARY KEY,
  recv_t double precision NOT NULL,
  tag text COLLATE "C" NOT NULL,
  t double precision NOT NULL,
  type text NOT NULL,
  body text NOT NULL);
CREATE INDEX IF NOT EXISTS raw_reports_recv_t ON raw_reports (recv_t);
CREATE OR REPLACE VIEW fixes_time AS SELECT to_timestamp(t) AS time, * FROM fixes;
INSERT INTO rtls_meta (key, value) VALUES ('schema_version', '1') ON CONFLICT (key) DO NOTHING;
)sql";

constexpr const char* kStage = R"sql(
CREATE TEMP TABLE IF NOT EXISTS fixes_stage (
  seq bigserial, tag text COLLATE "C" NOT NULL, t double precision NOT NULL,
  x double precision, y double precision, z double precision,
  cov_xx double precision, cov_xy double precision, cov_yy double precision,
  zone text, anchors integer NOT NULL, rejected text[] NOT NULL, residual double precision,
  source text NOT NULL, filtered boolean NOT NULL, json text NOT NULL) ON COMMIT DELETE ROWS
)sql";

// The rows of a Write go straight into `fixes` (COPY routes them to their partitions) when none
// of them is stored yet, the usual case; when one is (a redelivery: the COPY fails on the key)
// they go through the staging table and an upsert. The staging rows' seq keeps their order.
constexpr const char* kCopyFixes =
    "COPY fixes (tag, t, x, y, z, cov_xx, cov_xy, cov_yy, zone, anchors, rejected, residual, "
    "source, filtered, json) FROM STDIN";
constexpr const char* kCopyStage =
    "COPY fixes_stage (tag, t, x, y, z, cov_xx, cov_xy, cov_yy, zone, anchors, rejected, "
    "residual, source, filtered, json) FROM STDIN";
// The last of a batch's equal (tag, t) wins, and so does the batch over a stored row.
constexpr const char* kUpsertFixes =
    "INSERT INTO fixes (tag, t, x, y, z, cov_xx, cov_xy, cov_yy, zone, anchors, rejected, "
    "residual, source, filtered, json) "
    "SELECT DISTINCT ON (tag, t) tag, t, x, y, z, cov_xx, cov_xy, cov_yy, zone, anchors, "
    "rejected, residual, source, filtered, json FROM fixes_stage ORDER BY tag, t, seq DESC "
    "ON CONFLICT (tag, t) DO UPDATE SET x = excluded.x, y = excluded.y, z = excluded.z, "
    "cov_xx = excluded.cov_xx, cov_xy = excluded.cov_xy, cov_yy = excluded.cov_yy, "
    "zone = excluded.zone, anchors = excluded.anchors, rejected = excluded.rejected, "
    "residual = excluded.residual, source = excluded.source, filtered = excluded.filtered, "
    "json = excluded.json";
// $1 text[] of tags, $2 and $3 float8[] of their first and last t in the Write.
constexpr const char* kUpsertTagSpans =
    "INSERT INTO tags (id, kind, first_seen, last_seen) "
    "SELECT u.id, 'unknown', u.f, u.l FROM unnest($1::text[], $2::float8[], $3::float8[]) "
    "AS u(id, f, l) "
    "ON CONFLICT (id) DO UPDATE SET first_seen = least(tags.first_seen, excluded.first_seen), "
    "last_seen = greatest(tags.last_seen, excluded.last_seen) "
    "WHERE tags.first_seen IS NULL OR excluded.first_seen < tags.first_seen "
    "OR excluded.last_seen > tags.last_seen";
constexpr const char* kUpsertTagKind =
    "INSERT INTO tags (id, kind) VALUES ($1, $2) ON CONFLICT (id) DO UPDATE SET kind = "
    "excluded.kind";
constexpr const char* kUpsertItem =
    "INSERT INTO items (tag, x, y, z, sigma, since, shelf, zone, updated, state, level) VALUES "
    "($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11) ON CONFLICT (tag) DO UPDATE SET x = "
    "excluded.x, y = excluded.y, z = excluded.z, sigma = excluded.sigma, since = excluded.since, "
    "shelf = excluded.shelf, zone = excluded.zone, updated = excluded.updated, state = "
    "excluded.state, level = excluded.level";
constexpr const char* kCopyRaw = "COPY raw_reports (recv_t, tag, t, type, body) FROM STDIN";
double WallClockNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::string Num(double v) {
  std::string s;
  pg::AppendCopyDouble(v, &s);
  return s;
}

// Days since 1970-01-01 -> "YYYYMMDD" (Howard Hinnant's civil_from_days).
std::string DayName(std::int64_t z) {
  z += 719468;
  const std::int64_t era = (z >= 0 ? z : z - 146096) / 146097;
  const std::int64_t doe = z - era * 146097;
  const std::int64_t yoe = (doe - doe / 1460 + doe / 36524 - doe / 146096) / 365;
  const std::int64_t doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
  const std::int64_t mp = (5 * doy + 2) / 153;
  const std::int64_t d = doy - (153 * mp + 2) / 5 + 1;
  const std::int64_t m = mp < 10 ? mp + 3 : mp - 9;
  const std::int64_t y = yoe + era * 400 + (m <= 2 ? 1 : 0);
  char buf[16];
  std::snprintf(buf, sizeof(buf), "%04d%02d%02d", static_cast<int>(y), static_cast<int>(m),
                static_cast<int>(d));
  return buf;
}

// "YYYYMMDD" -> days since 1970-01-01 (days_from_civil); nullopt when it is not one.
std::optional<std::int64_t> DayOfName(std::string_view s) {
  if (s.size() != 8 ||
      !std::all_of(s.begin(), s.end(), [](char c) { return c >= '0' && c <= '9'; })) {
    return std::nullopt;
  }
  std::int64_t y = std::stoll(std::string(s.substr(0, 4)));
  const std::int64_t m = std::stoll(std::string(s.substr(4, 2)));
  const std::int64_t d = std::stoll(std::string(s.substr(6, 2)));
  y -= m <= 2 ? 1 : 0;
  const std::int64_t era = (y >= 0 ? y : y - 399) / 400;
  const std::int64_t yoe = y - era * 400;
  const std::int64_t doy = (153 * (m > 2 ? m - 3 : m + 9) + 2) / 5 + d - 1;
  const std::int64_t doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
  return era * 146097 + doe - 719468;
}

std::int64_t DayOf(double t) { return static_cast<std::int64_t>(std::floor(t / kDay)); }

void AppendCopyNumberOrNull(double v, std::string* out) {
  if (std::isfinite(v)) {
    pg::AppendCopyDouble(v, out);
  } else {
    out->append("\\N");  // the contract writes null for a non-finite number; SQL gets NULL
  }
}

// Column `c` of row `r`, a fix's stored JSON text, into *fix: as SqliteTrackStore reads its
// texts (db/track_chunk.h), so both give the same Fix (sigma_z included, which the typed columns,
// kept for SQL users, do not hold). Throws DbError when the text does not parse.
void ReadFix(const pg::Result& res, int r, int c, core::Fix* fix) {
  if (!chunk::ParseFixJson(res.Text(r, c), fix)) {
    throw DbError(
        0, "postgresql store: the stored fix text at row " + std::to_string(r) + " does not parse");
  }
}

TagRecord ReadTag(const pg::Result& res, int r) {
  TagRecord tag;
  tag.id = std::string(res.Text(r, 0));
  tag.kind = std::string(res.Text(r, 1));
  tag.first_seen = res.IsNull(r, 2) ? 0.0 : res.Double(r, 2);
  tag.last_seen = res.IsNull(r, 3) ? 0.0 : res.Double(r, 3);
  return tag;
}

ItemRecord ReadItem(const pg::Result& res, int r) {
  ItemRecord item;
  item.tag = std::string(res.Text(r, 0));
  item.pos = core::Vec3(res.Double(r, 1), res.Double(r, 2), res.Double(r, 3));
  item.sigma = res.Double(r, 4);
  item.since = res.Double(r, 5);
  item.shelf = std::string(res.Text(r, 6));
  item.zone = std::string(res.Text(r, 7));
  item.updated = res.Double(r, 8);
  if (!res.IsNull(r, 9)) item.state = std::string(res.Text(r, 9));
  if (!res.IsNull(r, 10)) item.level = static_cast<int>(res.Int(r, 10));
  return item;
}

}  // namespace

struct PgTrackStore::Impl {
  Impl(std::string c, PgOptions o)
      : conninfo(std::move(c)),
        options(o),
        reads(o.read_connections, [this] { return std::make_unique<pg::Connection>(conninfo); }) {}

  // Borrows a read connection for a scope (reopened first when it went bad).
  class Lease : public ConnectionPool<pg::Connection>::Lease {
   public:
    explicit Lease(Impl* impl) : ConnectionPool<pg::Connection>::Lease(&impl->reads) {
      (*this)->EnsureOpen();  // a throw here still returns the connection (the base's destructor)
    }
  };

  // The writer's connection, reopened (and its staging table made again) when it went bad.
  pg::Connection& W() {
    if (writer->EnsureOpen()) stage_ready = false;
    if (!stage_ready) {
      writer->Exec(kStage, "create staging table");
      stage_ready = true;
    }
    return *writer;
  }

  // On W(): the list is read again after a failed write, whose cause may be a lost connection.
  void LoadPartitions() {
    partitions.clear();
    pg::Result r = W().Exec(
        "SELECT c.relname FROM pg_inherits i JOIN pg_class c ON c.oid = i.inhrelid "
        "WHERE i.inhparent = 'fixes'::regclass",
        "list partitions");
    for (int i = 0; i < r.rows(); ++i) {
      const std::string_view name = r.Text(i, 0);
      if (name.substr(0, 6) != "fixes_") continue;
      if (const auto day = DayOfName(name.substr(6))) partitions.insert(*day);
    }
  }

  // Creates the partitions of `days` (and partitions_ahead days after the last) not made yet.
  void EnsurePartitions(const std::set<std::int64_t>& days) {
    if (days.empty()) return;
    std::set<std::int64_t> want = days;
    for (int i = 1; i <= options.partitions_ahead; ++i) {
      if (*days.rbegin() + i <= kMaxDay) want.insert(*days.rbegin() + i);
    }
    for (const std::int64_t day : want) {
      if (partitions.count(day) != 0) continue;
      const std::string name = "fixes_" + DayName(day);
      // IF NOT EXISTS: another node may have made it meanwhile (same name, same bounds).
      W().Exec("CREATE TABLE IF NOT EXISTS " + name + " PARTITION OF fixes FOR VALUES FROM (" +
                   Num(static_cast<double>(day) * kDay) + ") TO (" +
                   Num(static_cast<double>(day + 1) * kDay) + ")",
               "create partition " + name);
      partitions.insert(day);
    }
  }

  // One page of `tag`'s fixes in [from, to] (at most `limit` + 1 rows: the extra row's t is the
  // next page's start). Columns: t, json.
  pg::Result Page(const std::string& tag, double from, double to, int limit) {
    const std::string sql =
        "SELECT t, json FROM fixes WHERE tag = $1 AND t >= $2::float8 AND t <= $3::float8 "
        "ORDER BY t LIMIT $4";
    const std::string f = Num(from), t = Num(to), n = std::to_string(limit + 1);
    Lease lease(this);
    return lease->Exec(sql, {tag.c_str(), f.c_str(), t.c_str(), n.c_str()}, "read track");
  }

  std::vector<std::string> ScanIds(const std::vector<std::string>& tags) {
    std::vector<std::string> ids = tags;
    if (ids.empty()) {
      Lease lease(this);
      pg::Result r = lease->Exec("SELECT id FROM tags ORDER BY id", "list tags");
      for (int i = 0; i < r.rows(); ++i) ids.emplace_back(r.Text(i, 0));
    } else {
      std::sort(ids.begin(), ids.end());
      ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
    }
    return ids;
  }

  std::string conninfo;
  PgOptions options;

  std::mutex write_mu;  // Write / DeleteOlderThan: one at a time even if misused
  std::unique_ptr<pg::Connection> writer;
  bool stage_ready = false;
  std::set<std::int64_t> partitions;                       // days with a partition (under write_mu)
  bool partitions_stale = false;                           // a write failed: read the list again
  std::map<std::string, std::pair<double, double>> spans;  // a Write's tags: first and last t
  std::string copy_buf;
  std::string json_buf;

  ConnectionPool<pg::Connection> reads;
};

PgTrackStore::PgTrackStore(const std::string& conninfo, PgOptions options)
    : impl_(std::make_unique<Impl>(conninfo, options)) {
  Impl& im = *impl_;
  im.writer = std::make_unique<pg::Connection>(conninfo);
  {
    pg::Transaction tx(*im.writer);
    im.writer->Exec(kSchema, "create schema");
    tx.Commit();
  }
  pg::Result v = im.writer->Exec("SELECT value FROM rtls_meta WHERE key = 'schema_version'",
                                 "read schema version");
  const int version = v.rows() == 1 ? std::stoi(std::string(v.Text(0, 0))) : 0;
  if (version > kSchemaVersion) {
    throw DbError(0, "postgresql store has schema version " + std::to_string(version) +
                         ", newer than this build's " + std::to_string(kSchemaVersion));
  }
  std::lock_guard<std::mutex> lock(im.write_mu);
  im.LoadPartitions();  // on W(), which also makes the staging table
}

PgTrackStore::~PgTrackStore() = default;

int PgTrackStore::CurrentSchemaVersion() { return kSchemaVersion; }

void PgTrackStore::Write(const WriteBatch* batches, std::size_t count) {
  Impl& im = *impl_;
  std::lock_guard<std::mutex> lock(im.write_mu);
  // The rows for COPY, and the days they fall in.
  std::string& buf = im.copy_buf;
  buf.clear();
  im.spans.clear();
  std::set<std::int64_t> days;
  for (std::size_t b = 0; b < count; ++b) {
    for (const core::Fix& f : batches[b].fixes) {
      if (!std::isfinite(f.t)) continue;  // cannot be ordered or asked for; the codec refuses it
      const std::int64_t day = DayOf(f.t);
      if (day < kMinDay || day > kMaxDay) continue;
      days.insert(day);
      auto [span, fresh] = im.spans.try_emplace(f.tag, f.t, f.t);
      if (!fresh) {
        span->second.first = std::min(span->second.first, f.t);
        span->second.second = std::max(span->second.second, f.t);
      }
      pg::AppendCopyText(f.tag, &buf);
      buf.push_back('\t');
      pg::AppendCopyDouble(f.t, &buf);
      for (const double v :
           {f.pos.x(), f.pos.y(), f.pos.z(), f.cov(0, 0), f.cov(0, 1), f.cov(1, 1)}) {
        buf.push_back('\t');
        AppendCopyNumberOrNull(v, &buf);
      }
      buf.push_back('\t');
      if (f.zone.empty()) {
        buf.append("\\N");
      } else {
        pg::AppendCopyText(f.zone, &buf);
      }
      buf.push_back('\t');
      buf.append(std::to_string(f.anchors));
      buf.push_back('\t');
      im.json_buf.clear();
      pg::AppendArrayLiteral(f.rejected, &im.json_buf);
      pg::AppendCopyText(im.json_buf, &buf);
      buf.push_back('\t');
      AppendCopyNumberOrNull(f.residual, &buf);
      buf.push_back('\t');
      buf.append(core::FixSourceName(f.source));
      buf.append(f.filtered ? "\tt\t" : "\tf\t");
      im.json_buf.clear();
      core::AppendFixJson(f, &im.json_buf);
      pg::AppendCopyText(im.json_buf, &buf);
      buf.push_back('\n');
    }
  }
  // After a failed write the partition list is read again: another node's retention may have
  // dropped a day this one still thought it had (the insert then finds no partition).
  if (im.partitions_stale) {
    im.LoadPartitions();
    im.partitions_stale = false;
  }
  try {
    im.EnsurePartitions(days);
    WriteLocked(batches, count);
  } catch (const DbError&) {
    im.partitions_stale = true;
    throw;
  }
}

void PgTrackStore::WriteLocked(const WriteBatch* batches, std::size_t count) {
  Impl& im = *impl_;
  const std::string& buf = im.copy_buf;
  pg::Connection& w = im.W();
  pg::Transaction tx(w);
  for (std::size_t b = 0; b < count; ++b) {
    for (const TagRecord& tag : batches[b].tags) {
      const std::string kind = tag.kind.empty() ? "unknown" : tag.kind;
      w.Exec(kUpsertTagKind, {tag.id.c_str(), kind.c_str()}, "upsert tag kind");
    }
  }
  if (!buf.empty()) {
    bool copied = false;
    if (im.options.direct_copy) {
      w.Exec("SAVEPOINT copy_fixes", "savepoint");
      try {
        w.CopyIn(kCopyFixes, buf, "copy fixes");
        copied = true;
      } catch (const DbError& e) {
        if (e.code() != kUniqueViolation) throw;
        w.Exec("ROLLBACK TO SAVEPOINT copy_fixes", "rollback to savepoint");
      }
      if (copied) w.Exec("RELEASE SAVEPOINT copy_fixes", "release savepoint");
    }
    if (!copied) {
      w.CopyIn(kCopyStage, buf, "copy fixes to the staging table");
      w.Exec(kUpsertFixes, "upsert fixes");
    }
    std::string ids = "{", firsts = "{", lasts = "{";
    for (const auto& [tag, span] : im.spans) {
      if (ids.size() > 1) {
        ids.push_back(',');
        firsts.push_back(',');
        lasts.push_back(',');
      }
      pg::AppendArrayElement(tag, &ids);
      pg::AppendCopyDouble(span.first, &firsts);
      pg::AppendCopyDouble(span.second, &lasts);
    }
    ids.push_back('}');
    firsts.push_back('}');
    lasts.push_back('}');
    w.Exec(kUpsertTagSpans, {ids.c_str(), firsts.c_str(), lasts.c_str()}, "upsert tag spans");
  }
  const double wall = WallClockNow();
  std::string raw;
  for (std::size_t b = 0; b < count; ++b) {
    const WriteBatch& batch = batches[b];
    for (const ItemRecord& item : batch.items) {
      const std::string x = Num(item.pos.x()), y = Num(item.pos.y()), z = Num(item.pos.z()),
                        sigma = Num(item.sigma), since = Num(item.since),
                        updated = Num(item.updated);
      const std::string level = item.level ? std::to_string(*item.level) : std::string();
      w.Exec(kUpsertItem,
             {item.tag.c_str(), x.c_str(), y.c_str(), z.c_str(), sigma.c_str(), since.c_str(),
              item.shelf.empty() ? nullptr : item.shelf.c_str(),
              item.zone.empty() ? nullptr : item.zone.c_str(), updated.c_str(), item.state.c_str(),
              item.level ? level.c_str() : nullptr},
             "upsert item");
    }
    const double recv_t = batch.recv_t != 0.0 ? batch.recv_t : wall;
    for (const RawReport& r : batch.raw) {
      pg::AppendCopyDouble(r.recv_t != 0.0 ? r.recv_t : recv_t, &raw);
      raw.push_back('\t');
      pg::AppendCopyText(r.tag, &raw);
      raw.push_back('\t');
      pg::AppendCopyDouble(r.t, &raw);
      raw.push_back('\t');
      pg::AppendCopyText(r.type, &raw);
      raw.push_back('\t');
      pg::AppendCopyText(r.body, &raw);
      raw.push_back('\n');
    }
  }
  if (!raw.empty()) w.CopyIn(kCopyRaw, raw, "copy raw reports");
  tx.Commit();
}

std::int64_t PgTrackStore::DeleteOlderThan(double cutoff, std::int64_t max_rows) {
  Impl& im = *impl_;
  if (max_rows <= 0) return 0;
  std::lock_guard<std::mutex> lock(im.write_mu);
  pg::Connection& w = im.W();
  im.LoadPartitions();  // another node's retention may have dropped some
  std::int64_t deleted = 0;
  const std::int64_t cut_day = DayOf(cutoff);
  // Whole days before the cutoff's: dropped (each counted first, for the metrics).
  for (auto it = im.partitions.begin(); it != im.partitions.end() && *it < cut_day;) {
    const std::string name = "fixes_" + DayName(*it);
    pg::Transaction tx(w);
    pg::Result n = w.Exec("SELECT count(*) FROM " + name, "count partition " + name);
    w.Exec("DROP TABLE IF EXISTS " + name, "drop partition " + name);
    tx.Commit();
    deleted += n.Int(0, 0);
    it = im.partitions.erase(it);
  }
  // The cutoff's own day: its older rows, at most the budget's rest.
  if (deleted < max_rows && im.partitions.count(cut_day) != 0) {
    const std::string name = "fixes_" + DayName(cut_day);
    const std::string c = Num(cutoff), n = std::to_string(max_rows - deleted);
    pg::Result r = w.Exec("DELETE FROM " + name + " WHERE ctid = ANY(ARRAY(SELECT ctid FROM " +
                              name + " WHERE t < $1::float8 LIMIT $2))",
                          {c.c_str(), n.c_str()}, "delete old fixes");
    deleted += r.Affected();
  }
  if (deleted < max_rows) {
    const std::string c = Num(cutoff), n = std::to_string(max_rows - deleted);
    pg::Result r = w.Exec(
        "DELETE FROM raw_reports WHERE id IN (SELECT id FROM raw_reports WHERE recv_t < "
        "$1::float8 LIMIT $2)",
        {c.c_str(), n.c_str()}, "delete old raw reports");
    deleted += r.Affected();
  }
  return deleted;
}

TrackPage PgTrackStore::Track(const std::string& tag, double from, double to, int limit) {
  if (limit < 1) limit = 1;
  TrackPage page;
  const pg::Result r = impl_->Page(tag, from, to, limit);
  const int n = std::min(r.rows(), limit);
  page.points.resize(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    ReadFix(r, i, 1, &page.points[static_cast<std::size_t>(i)]);
  }
  if (r.rows() > limit) page.next = r.Double(limit, 0);
  return page;
}

TrackJsonPage PgTrackStore::AppendTrackPoints(const std::string& tag, double from, double to,
                                              int limit, std::string* out) {
  if (limit < 1) limit = 1;
  TrackJsonPage page;
  const pg::Result r = impl_->Page(tag, from, to, limit);
  const int n = std::min(r.rows(), limit);
  std::size_t bytes = 0;
  for (int i = 0; i < n; ++i) bytes += r.Text(i, 1).size() + 1;
  out->reserve(out->size() + bytes);
  for (int i = 0; i < n; ++i) {
    if (i > 0) out->push_back(',');
    out->append(r.Text(i, 1));
  }
  page.points = static_cast<std::size_t>(n);
  if (r.rows() > limit) page.next = r.Double(limit, 0);
  return page;
}

std::vector<TagRecord> PgTrackStore::Tags() {
  Impl::Lease lease(impl_.get());
  pg::Result r =
      lease->Exec("SELECT id, kind, first_seen, last_seen FROM tags ORDER BY id", "list tags");
  std::vector<TagRecord> out;
  out.reserve(static_cast<std::size_t>(r.rows()));
  for (int i = 0; i < r.rows(); ++i) out.push_back(ReadTag(r, i));
  return out;
}

std::optional<TagRecord> PgTrackStore::Tag(const std::string& id) {
  Impl::Lease lease(impl_.get());
  pg::Result r = lease->Exec("SELECT id, kind, first_seen, last_seen FROM tags WHERE id = $1",
                             {id.c_str()}, "read tag");
  if (r.rows() == 0) return std::nullopt;
  return ReadTag(r, 0);
}

std::vector<ItemRecord> PgTrackStore::Items() {
  Impl::Lease lease(impl_.get());
  pg::Result r = lease->Exec(
      "SELECT tag, x, y, z, sigma, since, shelf, zone, updated, state, level FROM items ORDER BY "
      "tag",
      "list items");
  std::vector<ItemRecord> out;
  for (int i = 0; i < r.rows(); ++i) out.push_back(ReadItem(r, i));
  return out;
}

std::optional<ItemRecord> PgTrackStore::Item(const std::string& tag) {
  Impl::Lease lease(impl_.get());
  pg::Result r = lease->Exec(
      "SELECT tag, x, y, z, sigma, since, shelf, zone, updated, state, level FROM items WHERE tag "
      "= $1",
      {tag.c_str()}, "read item");
  if (r.rows() == 0) return std::nullopt;
  return ReadItem(r, 0);
}

std::vector<core::Fix> PgTrackStore::LatestFixes() {
  Impl::Lease lease(impl_.get());
  // Per tag, its last row by the (tag, t) index of each partition.
  pg::Result r = lease->Exec(
      "SELECT f.json FROM tags g CROSS JOIN LATERAL (SELECT json FROM fixes WHERE tag = g.id "
      "ORDER BY t DESC LIMIT 1) f ORDER BY g.id",
      "read latest fixes");
  std::vector<core::Fix> out(static_cast<std::size_t>(r.rows()));
  for (int i = 0; i < r.rows(); ++i) ReadFix(r, i, 0, &out[static_cast<std::size_t>(i)]);
  return out;
}

std::int64_t PgTrackStore::ScanTracks(const std::vector<std::string>& tags, double from, double to,
                                      const FixVisitor& visit) {
  std::int64_t n = 0;
  for (const std::string& tag : impl_->ScanIds(tags)) {
    double start = from;
    for (;;) {
      // A page at a time; the connection is back in the pool before the visitor runs.
      TrackPage page = Track(tag, start, to, impl_->options.scan_page_rows);
      for (const core::Fix& f : page.points) {
        ++n;
        if (!visit(f)) return n;
      }
      if (!page.next) break;
      start = *page.next;
    }
  }
  return n;
}

std::int64_t PgTrackStore::ScanTrackJson(const std::vector<std::string>& tags, double from,
                                         double to, const FixJsonVisitor& visit) {
  std::int64_t n = 0;
  for (const std::string& tag : impl_->ScanIds(tags)) {
    double start = from;
    for (;;) {
      const int limit = std::max(1, impl_->options.scan_page_rows);
      const pg::Result r = impl_->Page(tag, start, to, limit);
      const int rows = std::min(r.rows(), limit);
      for (int i = 0; i < rows; ++i) {
        ++n;
        if (!visit(r.Text(i, 1))) return n;
      }
      if (r.rows() <= limit) break;
      start = r.Double(limit, 0);
    }
  }
  return n;
}

std::int64_t PgTrackStore::CountFixes() {
  Impl::Lease lease(impl_.get());
  pg::Result r = lease->Exec("SELECT count(*) FROM fixes", "count fixes");
  return r.Int(0, 0);
}

std::vector<std::string> PgTrackStore::Partitions() {
  std::lock_guard<std::mutex> lock(impl_->write_mu);
  impl_->LoadPartitions();
  std::vector<std::string> out;
  for (const std::int64_t day : impl_->partitions) out.push_back("fixes_" + DayName(day));
  return out;
}

}  // namespace rtls::db
