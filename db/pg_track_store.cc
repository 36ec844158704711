// PgTrackStore: one write connection (the writer thread's) and a pool of read connections.
// Schema v2 (created at the first open; docs/postgresql.md):
//   fix_chunks(tag, t0, t1, n, ts float8[], ends int[], json) PRIMARY KEY (tag, t1),
//     PARTITION BY RANGE (t1): fix_chunks_YYYYMMDD, one a UTC day [day * 86400, (day + 1) * 86400)
//     A row is one tag's consecutive fixes (at most kChunkSpan seconds, one day, chunk_fixes
//     fixes), ordered by t without repeats: `json` is their Fix JSON texts joined by ',', `ts`
//     their times and `ends` the byte offset where each text ends. Per tag, chunks are disjoint in
//     time (a write that overlaps stored chunks merges them), so t1 orders them.
//   fixes: a view with a row a fix (the contract's fields) for SQL users
//   tags(id, kind, first_seen, last_seen), items(tag, ...), raw_reports(id, recv_t, ...)
//   rtls_meta(key, value): schema_version
// Text columns are COLLATE "C" so that ORDER BY is byte order, as SQLite's and std::sort's.
#include "db/pg_track_store.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <limits>
#include <map>
#include <mutex>
#include <set>
#include <string>
#include <unordered_map>
#include <utility>

#include "core/fix_json.h"
#include "db/connection_pool.h"
#include "db/pg.h"
#include "db/pg_chunk.h"
#include "db/track_chunk.h"
#include "db/wall_clock.h"

namespace rtls::db {
namespace {

constexpr int kSchemaVersion = 2;
constexpr double kDay = 86400.0;
// A chunk's fixes span at most this (t1 - t0, s): a read of [from, to] needs only the chunks
// with from <= t1 <= to + kChunkSpan, one range of the (tag, t1) key. Part of the schema.
constexpr double kChunkSpan = 60.0;
// Partitions are named for years 1..9999; a fix outside them is not stored (as a non-finite t).
constexpr std::int64_t kMinDay = -719162;  // 0001-01-01
constexpr std::int64_t kMaxDay = 2932896;  // 9999-12-31
// Writers of the same tags (two nodes after a failover) take the advisory locks of their tags'
// buckets, in order, for the transaction: a tag's overlap check and insert are not interleaved.
constexpr int kLockSpace = 7263513;
constexpr std::uint32_t kLockBuckets = 64;

constexpr const char* kSchema = R"sql(
SET LOCAL client_min_messages = warning;
SELECT pg_advisory_xact_lock(7263512);  -- nodes starting together create it once
CREATE TABLE IF NOT EXISTS rtls_meta (key text PRIMARY KEY, value text NOT NULL);
CREATE TABLE IF NOT EXISTS fix_chunks (
  tag text COLLATE "C" NOT NULL,
  t0 double precision NOT NULL,
  t1 double precision NOT NULL,
  n integer NOT NULL,
  ts double precision[] NOT NULL,
  ends integer[] NOT NULL,
  json text COMPRESSION lz4 NOT NULL,
  PRIMARY KEY (tag, t1)
) PARTITION BY RANGE (t1);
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
CREATE OR REPLACE VIEW fixes AS
  SELECT c.tag, f.t, f.x, f.y, f.z, f.sigma_z, f.cov[1] AS cov_xx, f.cov[2] AS cov_xy,
         f.cov[3] AS cov_yy, f.zone, f.anchors, f.rejected, f.residual, f.source, f.filtered,
         j.value::text AS json, c.t0 AS chunk_t0, c.t1 AS chunk_t1
    FROM fix_chunks c
    CROSS JOIN LATERAL json_array_elements(('[' || c.json || ']')::json) AS j
    CROSS JOIN LATERAL json_to_record(j.value) AS f(t double precision, x double precision,
      y double precision, z double precision, sigma_z double precision,
      cov double precision[], zone text, anchors integer, rejected text[],
      residual double precision, source text, filtered boolean);
CREATE OR REPLACE VIEW fixes_time AS SELECT to_timestamp(t) AS time, * FROM fixes;
INSERT INTO rtls_meta (key, value) VALUES ('schema_version', '2') ON CONFLICT (key) DO NOTHING;
)sql";

constexpr const char* kCopyChunks = "COPY fix_chunks (tag, t0, t1, n, ts, ends, json) FROM STDIN";
// $1 text[] tags, $2 and $3 float8[] the first and last t of each in this write: the stored chunks
// that overlap [first, last], with the index of their tag (1-based).
// With them, the tag's last chunk before them when it is small ($4: n below) and the merge keeps
// within kChunkSpan: fixes that come a few at a time grow the tag's last chunk instead of making
// chunks of a few fixes each.
constexpr const char* kOverlaps =
    "SELECT u.i, c.t1, c.ts, c.ends, c.json FROM unnest($1::text[], $2::float8[], $3::float8[]) "
    "WITH ORDINALITY AS u(tag, lo, hi, i) CROSS JOIN LATERAL ("
    "SELECT t1, ts, ends, json FROM fix_chunks WHERE tag = u.tag AND t1 >= u.lo AND "
    "t1 <= u.hi + 60 AND t0 <= u.hi "
    "UNION ALL SELECT t1, ts, ends, json FROM (SELECT t0, t1, n, ts, ends, json FROM fix_chunks "
    "WHERE tag = u.tag AND t1 < u.lo AND t1 >= u.hi - 60 ORDER BY t1 DESC LIMIT 1) p "
    "WHERE p.n < $4::int AND p.t0 >= u.hi - 60) c";
constexpr const char* kDeleteChunks =
    "DELETE FROM fix_chunks c USING unnest($1::text[], $2::float8[]) AS d(tag, t1) "
    "WHERE c.tag = d.tag AND c.t1 = d.t1";
// The chunks holding fixes of $1 in [$2, $3] by t, at most $4 of them.
constexpr const char* kReadChunks =
    "SELECT t0, t1, n, ts, ends, json FROM fix_chunks WHERE tag = $1 AND t1 >= $2::float8 AND "
    "t1 <= $3::float8 + 60 AND t0 <= $3::float8 ORDER BY t1 LIMIT $4";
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

std::string PartitionName(std::int64_t day) { return "fix_chunks_" + DayName(day); }

// FNV-1a: the same bucket on every node and build (std::hash is neither).
std::uint32_t LockBucket(std::string_view tag) {
  std::uint32_t h = 2166136261u;
  for (const char c : tag) h = (h ^ static_cast<unsigned char>(c)) * 16777619u;
  return h % kLockBuckets;
}

// One fix of a chunk being built: its t and text, and its order of arrival (a later one of an
// equal t wins; stored fixes come before a write's).
struct Entry {
  double t;
  std::string_view json;
  std::size_t seq;
};

// Sorts by t and keeps, of equal times, the one of the highest seq (the latest).
void SortKeepingTheLast(std::vector<Entry>* e) {
  std::stable_sort(e->begin(), e->end(), [](const Entry& a, const Entry& b) {
    return a.t < b.t || (a.t == b.t && a.seq < b.seq);
  });
  std::vector<Entry> kept;
  kept.reserve(e->size());
  for (const Entry& x : *e) {
    if (!kept.empty() && kept.back().t == x.t) {
      kept.back() = x;
    } else {
      kept.push_back(x);
    }
  }
  *e = std::move(kept);
}

// Row `r`'s ts, ends and json columns, from column `c`, into *chunk (views into `res`, which must
// outlive it); throws DbError naming the tag when they disagree.
void ParseChunk(const pg::Result& res, int r, int c, const std::string& tag,
                pg::StoredChunk* chunk) {
  if (!chunk->Parse(res.Text(r, c), res.Text(r, c + 1), res.Text(r, c + 2))) {
    throw DbError(0, "postgresql store: a stored chunk of tag '" + tag + "' is malformed");
  }
}

// Appends the COPY rows of `tag`'s entries (sorted by t, no repeats) cut into chunks: a new one
// when the day changes, the span would pass kChunkSpan or the chunk has `max_fixes`.
void AppendChunkRows(const std::string& tag, const std::vector<Entry>& entries, int max_fixes,
                     std::string* out, std::string* json) {
  std::size_t begin = 0;
  while (begin < entries.size()) {
    const double t0 = entries[begin].t;
    const std::int64_t day = DayOf(t0);
    std::size_t end = begin + 1;
    while (end < entries.size() && end - begin < static_cast<std::size_t>(max_fixes) &&
           entries[end].t - t0 <= kChunkSpan && DayOf(entries[end].t) == day) {
      ++end;
    }
    pg::AppendCopyText(tag, out);
    out->push_back('\t');
    pg::AppendCopyDouble(t0, out);
    out->push_back('\t');
    pg::AppendCopyDouble(entries[end - 1].t, out);
    out->push_back('\t');
    out->append(std::to_string(end - begin));
    out->append("\t{");
    for (std::size_t i = begin; i < end; ++i) {
      if (i > begin) out->push_back(',');
      pg::AppendCopyDouble(entries[i].t, out);
    }
    out->append("}\t{");
    json->clear();
    for (std::size_t i = begin; i < end; ++i) {
      if (i > begin) {
        out->push_back(',');
        json->push_back(',');
      }
      json->append(entries[i].json);
      out->append(std::to_string(json->size()));
    }
    out->append("}\t");
    pg::AppendCopyText(*json, out);
    out->push_back('\n');
    begin = end;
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

// Reads a stored fix text into *fix as SqliteTrackStore reads its texts (db/track_chunk.h), so
// both give the same Fix (sigma_z included).
void ParseStoredFix(std::string_view json, const std::string& tag, core::Fix* fix) {
  if (!chunk::ParseFixJson(json, fix)) {
    throw DbError(0, "postgresql store: a stored fix text of tag '" + tag + "' does not parse");
  }
}

// Receives the fixes of a read one at a time (t and text, valid during the call).
using FixTextSink = std::function<void(double t, std::string_view json)>;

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

  // The writer's connection, reopened when it went bad.
  pg::Connection& W() {
    writer->EnsureOpen();
    return *writer;
  }

  // On W(): the list is read again after a failed write, whose cause may be a lost connection.
  void LoadPartitions() {
    partitions.clear();
    pg::Result r = W().Exec(
        "SELECT c.relname FROM pg_inherits i JOIN pg_class c ON c.oid = i.inhrelid "
        "WHERE i.inhparent = 'fix_chunks'::regclass",
        "list partitions");
    const std::string_view prefix = "fix_chunks_";
    for (int i = 0; i < r.rows(); ++i) {
      const std::string_view name = r.Text(i, 0);
      if (name.substr(0, prefix.size()) != prefix) continue;
      if (const auto day = DayOfName(name.substr(prefix.size()))) partitions.insert(*day);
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
      const std::string name = PartitionName(day);
      // IF NOT EXISTS: another node may have made it meanwhile (same name, same bounds); one
      // making it at the same moment can still fail this with a duplicate (42P07, or 23505 on a
      // catalog index): then the partition is there, which is all this needs.
      try {
        W().Exec("CREATE TABLE IF NOT EXISTS " + name +
                     " PARTITION OF fix_chunks FOR VALUES FROM (" +
                     Num(static_cast<double>(day) * kDay) + ") TO (" +
                     Num(static_cast<double>(day + 1) * kDay) + ")",
                 "create partition " + name);
      } catch (const DbError&) {
        const pg::Result r = W().Exec("SELECT to_regclass('" + name + "') IS NOT NULL",
                                      "look for partition " + name);
        if (r.rows() != 1 || !r.Bool(0, 0)) throw;
      }
      partitions.insert(day);
    }
  }

  // Reads at most `limit` fixes of `tag` with from <= t <= to, in order of t, on one read
  // connection: a chunk wholly inside the range and the limit is appended to *joined as it is
  // stored (comma-separated texts); otherwise (or with joined null) each fix goes to `each`.
  TrackJsonPage Read(const std::string& tag, double from, double to, int limit, std::string* joined,
                     const FixTextSink& each) {
    TrackJsonPage page;
    if (!(from <= to)) return page;
    const std::size_t want = static_cast<std::size_t>(std::max(1, limit));
    // Chunks a query: enough for `limit` fixes at ~37 a chunk, at least 2 (one for `next`).
    const int rows = std::clamp(limit / 16 + 2, 2, 4096);
    const std::string t = Num(to), n = std::to_string(rows);
    double start = from;  // the t1 the next query starts at
    pg::StoredChunk chunk;
    Lease lease(this);
    for (;;) {
      const std::string f = Num(start);
      const pg::Result r = lease->ExecPrepared(
          kReadChunks, {tag.c_str(), f.c_str(), t.c_str(), n.c_str()}, "read track");
      for (int i = 0; i < r.rows(); ++i) {
        const double t0 = r.Double(i, 0), t1 = r.Double(i, 1);
        const std::size_t count = static_cast<std::size_t>(r.Int(i, 2));
        if (joined != nullptr && page.points < want && t0 >= from && t1 <= to &&
            page.points + count <= want) {
          if (page.points > 0) joined->push_back(',');
          joined->append(r.Text(i, 5));
          page.points += count;
          continue;
        }
        ParseChunk(r, i, 3, tag, &chunk);
        for (std::size_t k = 0; k < chunk.size(); ++k) {
          const double tk = chunk.t(k);
          if (tk < from) continue;
          if (tk > to) return page;  // later chunks start after this one's end
          if (page.points == want) {
            page.next = tk;
            return page;
          }
          if (joined != nullptr) {
            if (page.points > 0) joined->push_back(',');
            joined->append(chunk.text(k));
          } else {
            each(tk, chunk.text(k));
          }
          ++page.points;
        }
      }
      if (r.rows() < rows) return page;
      start = std::nextafter(r.Double(r.rows() - 1, 1), std::numeric_limits<double>::infinity());
    }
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
  std::set<std::int64_t> partitions;  // days with a partition (under write_mu)
  bool partitions_stale = false;      // a write failed: read the list again
  std::string texts;                  // a Write's fix texts, one after another
  std::string copy_buf;
  std::string json_buf;

  ConnectionPool<pg::Connection> reads;
};

PgTrackStore::PgTrackStore(const std::string& conninfo, PgOptions options)
    : impl_(std::make_unique<Impl>(conninfo, options)) {
  Impl& im = *impl_;
  im.writer = std::make_unique<pg::Connection>(conninfo);
  // A database of schema 1 (a row a fix, in a table named fixes) is not changed: say so.
  const pg::Result v1 = im.writer->Exec(
      "SELECT relkind FROM pg_class WHERE oid = to_regclass('fixes') AND relkind <> 'v'",
      "read schema version");
  if (v1.rows() > 0) {
    throw DbError(0,
                  "postgresql store has schema version 1 (a table of a row a fix); this build "
                  "writes version 2 (fix_chunks): use an empty database (docs/postgresql.md)");
  }
  {
    pg::Transaction tx(*im.writer);
    im.writer->Exec(kSchema, "create schema");
    tx.Commit();
  }
  pg::Result v = im.writer->Exec("SELECT value FROM rtls_meta WHERE key = 'schema_version'",
                                 "read schema version");
  const int version = v.rows() == 1 ? std::stoi(std::string(v.Text(0, 0))) : 0;
  if (version != kSchemaVersion) {
    throw DbError(0, "postgresql store has schema version " + std::to_string(version) +
                         ", this build reads version " + std::to_string(kSchemaVersion));
  }
  std::lock_guard<std::mutex> lock(im.write_mu);
  im.LoadPartitions();
}

PgTrackStore::~PgTrackStore() = default;

int PgTrackStore::CurrentSchemaVersion() { return kSchemaVersion; }

void PgTrackStore::Write(const WriteBatch* batches, std::size_t count) {
  Impl& im = *impl_;
  std::lock_guard<std::mutex> lock(im.write_mu);
  // After a failed write the partition list is read again: another node's retention may have
  // dropped a day this one still thought it had (the insert then finds no partition).
  if (im.partitions_stale) {
    im.LoadPartitions();
    im.partitions_stale = false;
  }
  try {
    WriteLocked(batches, count);
  } catch (const DbError&) {
    im.partitions_stale = true;
    throw;
  }
}

void PgTrackStore::WriteLocked(const WriteBatch* batches, std::size_t count) {
  Impl& im = *impl_;
  // The fixes' texts, grouped by tag in order of arrival.
  std::string& texts = im.texts;
  texts.clear();
  struct Pending {
    double t;
    std::size_t begin, end, seq;  // seq from 1: stored fixes are 0
  };
  std::map<std::string, std::vector<Pending>> by_tag;
  std::set<std::int64_t> days;
  std::size_t seq = 1;
  for (std::size_t b = 0; b < count; ++b) {
    for (const core::Fix& f : batches[b].fixes) {
      if (!std::isfinite(f.t)) continue;  // cannot be ordered or asked for; the codec refuses it
      const std::int64_t day = DayOf(f.t);
      if (day < kMinDay || day > kMaxDay) continue;
      days.insert(day);
      const std::size_t begin = texts.size();
      core::AppendFixJson(f, &texts);
      by_tag[f.tag].push_back(Pending{f.t, begin, texts.size(), seq++});
    }
  }
  // Per tag: sorted by t, the last of equal times kept; the tag's span.
  std::vector<std::string> tags;
  std::vector<std::vector<Entry>> entries;
  std::string ids = "{", firsts = "{", lasts = "{";
  std::vector<std::uint32_t> buckets;
  for (auto& [tag, pending] : by_tag) {
    std::vector<Entry> e;
    e.reserve(pending.size());
    for (const Pending& p : pending) {
      e.push_back(Entry{p.t, std::string_view(texts).substr(p.begin, p.end - p.begin), p.seq});
    }
    SortKeepingTheLast(&e);
    if (ids.size() > 1) {
      ids.push_back(',');
      firsts.push_back(',');
      lasts.push_back(',');
    }
    pg::AppendArrayElement(tag, &ids);
    pg::AppendCopyDouble(e.front().t, &firsts);
    pg::AppendCopyDouble(e.back().t, &lasts);
    buckets.push_back(LockBucket(tag));
    tags.push_back(tag);
    entries.push_back(std::move(e));
  }
  ids.push_back('}');
  firsts.push_back('}');
  lasts.push_back('}');
  std::sort(buckets.begin(), buckets.end());
  buckets.erase(std::unique(buckets.begin(), buckets.end()), buckets.end());

  im.EnsurePartitions(days);
  pg::Connection& w = im.W();
  pg::Transaction tx(w);
  for (std::size_t b = 0; b < count; ++b) {
    for (const TagRecord& tag : batches[b].tags) {
      const std::string kind = tag.kind.empty() ? "unknown" : tag.kind;
      w.ExecPrepared(kUpsertTagKind, {tag.id.c_str(), kind.c_str()}, "upsert tag kind");
    }
  }
  if (!tags.empty()) {
    std::string locks = "{";
    for (const std::uint32_t bucket : buckets) {
      if (locks.size() > 1) locks.push_back(',');
      locks.append(std::to_string(bucket));
    }
    locks.push_back('}');
    w.ExecPrepared("SELECT pg_advisory_xact_lock(" + std::to_string(kLockSpace) +
                       ", b) FROM unnest($1::int[]) AS b",
                   {locks.c_str()}, "lock the tags");
    const std::string merge_below = std::to_string(im.options.merge_below);
    // Stored chunks this write overlaps (a redelivery, late fixes) are merged with it: read,
    // deleted, and written again with the new fixes (a new fix of an equal t wins).
    const pg::Result overlaps =
        w.ExecPrepared(kOverlaps, {ids.c_str(), firsts.c_str(), lasts.c_str(), merge_below.c_str()},
                       "read overlapping chunks");
    if (overlaps.rows() > 0) {
      std::string del_tags = "{", del_t1 = "{";
      std::vector<pg::StoredChunk> stored(static_cast<std::size_t>(overlaps.rows()));
      for (int r = 0; r < overlaps.rows(); ++r) {
        const std::size_t g = static_cast<std::size_t>(overlaps.Int(r, 0)) - 1;
        if (g >= tags.size()) throw DbError(0, "postgresql store: bad overlap row");
        pg::StoredChunk& c = stored[static_cast<std::size_t>(r)];
        ParseChunk(overlaps, r, 2, tags[g], &c);
        for (std::size_t k = 0; k < c.size(); ++k)
          entries[g].push_back(Entry{c.t(k), c.text(k), 0});
        if (del_tags.size() > 1) {
          del_tags.push_back(',');
          del_t1.push_back(',');
        }
        pg::AppendArrayElement(tags[g], &del_tags);
        pg::AppendCopyDouble(overlaps.Double(r, 1), &del_t1);
      }
      del_tags.push_back('}');
      del_t1.push_back('}');
      w.Exec(kDeleteChunks, {del_tags.c_str(), del_t1.c_str()}, "delete merged chunks");
      for (std::vector<Entry>& e : entries) SortKeepingTheLast(&e);
    }
    im.copy_buf.clear();
    for (std::size_t g = 0; g < tags.size(); ++g) {
      AppendChunkRows(tags[g], entries[g], im.options.chunk_fixes, &im.copy_buf, &im.json_buf);
    }
    w.CopyIn(kCopyChunks, im.copy_buf, "copy fix chunks");
    w.ExecPrepared(kUpsertTagSpans, {ids.c_str(), firsts.c_str(), lasts.c_str()},
                   "upsert tag spans");
  }
  const double wall = db::WallClockNow();
  std::string raw;
  for (std::size_t b = 0; b < count; ++b) {
    const WriteBatch& batch = batches[b];
    for (const ItemRecord& item : batch.items) {
      const std::string x = Num(item.pos.x()), y = Num(item.pos.y()), z = Num(item.pos.z()),
                        sigma = Num(item.sigma), since = Num(item.since),
                        updated = Num(item.updated);
      const std::string level = item.level ? std::to_string(*item.level) : std::string();
      w.ExecPrepared(kUpsertItem,
                     {item.tag.c_str(), x.c_str(), y.c_str(), z.c_str(), sigma.c_str(),
                      since.c_str(), item.shelf.empty() ? nullptr : item.shelf.c_str(),
                      item.zone.empty() ? nullptr : item.zone.c_str(), updated.c_str(),
                      item.state.c_str(), item.level ? level.c_str() : nullptr},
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
    const std::string name = PartitionName(*it);
    pg::Transaction tx(w);
    pg::Result n = w.Exec("SELECT coalesce(sum(n), 0) FROM " + name, "count partition " + name);
    w.Exec("DROP TABLE IF EXISTS " + name, "drop partition " + name);
    tx.Commit();
    deleted += n.Int(0, 0);
    it = im.partitions.erase(it);
  }
  // The cutoff's own day: its chunks older than the cutoff deleted, the one across it (or the one
  // the budget ends in) written again without its old fixes, up to the budget's rest.
  if (deleted < max_rows && im.partitions.count(cut_day) != 0) {
    const std::string name = PartitionName(cut_day);
    const std::string c = Num(cutoff);
    pg::Transaction tx(w);
    const pg::Result r =
        w.Exec("SELECT tag, t1, n FROM " + name + " WHERE t0 < $1::float8 ORDER BY tag, t1",
               {c.c_str()}, "list old chunks");
    std::string del_tags = "{", del_t1 = "{";
    for (int i = 0; i < r.rows() && deleted < max_rows; ++i) {
      const std::string tag(r.Text(i, 0));
      const std::string t1 = Num(r.Double(i, 1));
      const std::int64_t n = r.Int(i, 2);
      if (r.Double(i, 1) < cutoff && n <= max_rows - deleted) {
        if (del_tags.size() > 1) {
          del_tags.push_back(',');
          del_t1.push_back(',');
        }
        pg::AppendArrayElement(tag, &del_tags);
        del_t1.append(t1);
        deleted += n;
        continue;
      }
      const pg::Result one = w.Exec(
          "SELECT ts, ends, json FROM " + name + " WHERE tag = $1 AND t1 = $2::float8 FOR UPDATE",
          {tag.c_str(), t1.c_str()}, "read a chunk across the cutoff");
      if (one.rows() != 1) continue;
      pg::StoredChunk chunk;
      ParseChunk(one, 0, 0, tag, &chunk);
      std::size_t k = 0;  // fixes dropped from the front
      while (k < chunk.size() && chunk.t(k) < cutoff &&
             static_cast<std::int64_t>(k) < max_rows - deleted) {
        ++k;
      }
      if (k == 0) continue;
      std::vector<Entry> rest;
      for (std::size_t j = k; j < chunk.size(); ++j)
        rest.push_back(Entry{chunk.t(j), chunk.text(j), 0});
      w.Exec("DELETE FROM " + name + " WHERE tag = $1 AND t1 = $2::float8",
             {tag.c_str(), t1.c_str()}, "delete a chunk across the cutoff");
      im.copy_buf.clear();
      AppendChunkRows(tag, rest, std::max(im.options.chunk_fixes, static_cast<int>(chunk.size())),
                      &im.copy_buf, &im.json_buf);
      if (!im.copy_buf.empty()) w.CopyIn(kCopyChunks, im.copy_buf, "copy a trimmed chunk");
      deleted += static_cast<std::int64_t>(k);
    }
    del_tags.push_back('}');
    del_t1.push_back('}');
    if (del_tags.size() > 2) {
      w.Exec(kDeleteChunks, {del_tags.c_str(), del_t1.c_str()}, "delete old chunks");
    }
    tx.Commit();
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
  TrackPage page;
  const TrackJsonPage p =
      impl_->Read(tag, from, to, limit, nullptr, [&](double, std::string_view json) {
        ParseStoredFix(json, tag, &page.points.emplace_back());
      });
  page.next = p.next;
  return page;
}

TrackJsonPage PgTrackStore::AppendTrackPoints(const std::string& tag, double from, double to,
                                              int limit, std::string* out) {
  return impl_->Read(tag, from, to, limit, out, nullptr);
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
  // Per tag, its last chunk by the (tag, t1) key of each partition.
  pg::Result r = lease->Exec(
      "SELECT g.id, c.ts, c.ends, c.json FROM tags g CROSS JOIN LATERAL (SELECT ts, ends, json "
      "FROM fix_chunks WHERE tag = g.id ORDER BY t1 DESC LIMIT 1) c ORDER BY g.id",
      "read latest fixes");
  std::vector<core::Fix> out(static_cast<std::size_t>(r.rows()));
  pg::StoredChunk chunk;
  for (int i = 0; i < r.rows(); ++i) {
    const std::string tag(r.Text(i, 0));
    ParseChunk(r, i, 1, tag, &chunk);
    ParseStoredFix(chunk.text(chunk.size() - 1), tag, &out[static_cast<std::size_t>(i)]);
  }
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
  std::string texts;
  std::vector<std::size_t> ends;
  for (const std::string& tag : impl_->ScanIds(tags)) {
    double start = from;
    for (;;) {
      // A page's texts are copied out; the connection is back in the pool before visiting.
      texts.clear();
      ends.clear();
      const TrackJsonPage page = impl_->Read(tag, start, to, impl_->options.scan_page_rows, nullptr,
                                             [&](double, std::string_view json) {
                                               texts.append(json);
                                               ends.push_back(texts.size());
                                             });
      std::size_t begin = 0;
      for (const std::size_t end : ends) {
        ++n;
        if (!visit(std::string_view(texts).substr(begin, end - begin))) return n;
        begin = end;
      }
      if (!page.next) break;
      start = *page.next;
    }
  }
  return n;
}

std::int64_t PgTrackStore::CountFixes() {
  Impl::Lease lease(impl_.get());
  pg::Result r = lease->Exec("SELECT coalesce(sum(n), 0) FROM fix_chunks", "count fixes");
  return r.Int(0, 0);
}

std::vector<std::string> PgTrackStore::Partitions() {
  std::lock_guard<std::mutex> lock(impl_->write_mu);
  impl_->LoadPartitions();
  std::vector<std::string> out;
  for (const std::int64_t day : impl_->partitions) out.push_back(PartitionName(day));
  return out;
}

}  // namespace rtls::db
