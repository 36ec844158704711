// SqliteTrackStore: one write connection (the writer thread's) and a pool of read connections;
// WAL lets the readers run beside the writer, each on its own snapshot.
//
// Fixes (schema v4, db/schema.cc): a Write appends its fixes as one row of binary records to
// track_log and to each tag's in-memory tail; a tail that holds options.chunk_fixes fixes, or whose
// oldest fix is options.chunk_max_age_s old, is sealed: its fixes become one track_chunks row of
// JSON texts, in the same transaction that writes it, and log rows no open tail needs are deleted.
// So every accepted fix is in the file at its Write's commit (the log is replayed at open), and a
// tag's track is a few large rows read in order.
//
// Invariants, per tag: chunks are disjoint in time and ordered; every tail fix is later than the
// tag's last chunk. A fix at or before the last chunk's end (a late or repeated one) is merged into
// its chunk directly, inside the Write. Readers copy a tag's tail first, then read chunks only
// below the tail's first time: a tail sealed meanwhile is then read once, from the copy.
//
// WAL checkpoints run on a thread of the store's own with its own connection, so a commit is a WAL
// append and nothing else; their last round holds the writer for a moment so that the WAL can
// start again from its beginning.
//
// The parts, each in a file of its own: the read pool (sqlite_read_pool), the tails
// (sqlite_tails), sealing and the chunk table's writes (sqlite_chunks), the write path
// (sqlite_write_path) and the checkpointer (sqlite_checkpointer). This file opens the store and
// holds the read path.
#include "db/sqlite_track_store.h"

#include <sqlite3.h>

#include <algorithm>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "db/schema.h"
#include "db/sqlite.h"
#include "db/sqlite_checkpointer.h"
#include "db/sqlite_read_pool.h"
#include "db/sqlite_store_common.h"
#include "db/sqlite_tails.h"
#include "db/sqlite_write_path.h"
#include "db/track_chunk.h"

namespace rtls::db {
namespace {

using sqlite::Connection;
using sqlite::ScopedReset;
using sqlite::Statement;
using sqlite_store::AppendRecordJson;
using sqlite_store::Corrupt;
using sqlite_store::kInf;
using sqlite_store::ReadPool;
using sqlite_store::TailEntry;

// The read path's statements (prepared per read connection, keyed by these literals).
constexpr const char* kLastChunk =
    "SELECT id, t0, t1, data FROM track_chunks WHERE tag = ?1 ORDER BY t0 DESC LIMIT 1";
// A page of chunks for [?2, ?3]: from the one holding ?2 (or the first after it) ...
constexpr const char* kChunksFrom =
    "SELECT t0, data FROM track_chunks WHERE tag = ?1 AND t0 >= coalesce("
    "(SELECT t0 FROM track_chunks WHERE tag = ?1 AND t0 <= ?2 ORDER BY t0 DESC LIMIT 1), ?2) "
    "AND t0 <= ?3 ORDER BY t0 LIMIT ?4";
// ... and the pages after a chunk starting at ?2.
constexpr const char* kChunksAfter =
    "SELECT t0, data FROM track_chunks WHERE tag = ?1 AND t0 > ?2 AND t0 <= ?3 ORDER BY t0 LIMIT "
    "?4";
constexpr const char* kCountChunked = "SELECT coalesce(sum(n), 0) FROM track_chunks";
constexpr const char* kTagIds = "SELECT id FROM tags ORDER BY id";
constexpr const char* kTags = "SELECT id, kind, first_seen, last_seen FROM tags ORDER BY id";
constexpr const char* kTag = "SELECT id, kind, first_seen, last_seen FROM tags WHERE id = ?1";
constexpr const char* kItems =
    "SELECT tag, x, y, z, sigma, since, shelf, zone, updated, state, level FROM items ORDER BY tag";
constexpr const char* kItem =
    "SELECT tag, x, y, z, sigma, since, shelf, zone, updated, state, level FROM items WHERE tag = "
    "?1";

TagRecord ReadTag(const Statement& s) {
  TagRecord tag;
  tag.id = std::string(s.ColumnText(0));
  tag.kind = std::string(s.ColumnText(1));
  tag.first_seen = s.ColumnIsNull(2) ? 0.0 : s.ColumnDouble(2);
  tag.last_seen = s.ColumnIsNull(3) ? 0.0 : s.ColumnDouble(3);
  return tag;
}

ItemRecord ReadItem(const Statement& s) {
  ItemRecord item;
  item.tag = std::string(s.ColumnText(0));
  item.pos = core::Vec3(s.ColumnDouble(1), s.ColumnDouble(2), s.ColumnDouble(3));
  item.sigma = s.ColumnDouble(4);
  item.since = s.ColumnDouble(5);
  item.shelf = std::string(s.ColumnText(6));
  item.zone = std::string(s.ColumnText(7));
  item.updated = s.ColumnDouble(8);
  if (!s.ColumnIsNull(9)) item.state = std::string(s.ColumnText(9));
  if (!s.ColumnIsNull(10)) item.level = static_cast<int>(s.ColumnInt(10));
  return item;
}

}  // namespace

struct SqliteTrackStore::Impl {
  Impl(const std::string& p, SqliteOptions o) : path(p), options(o), reads(p, o) {}

  // The tags a scan visits: the given ones sorted and without repeats, or every stored tag.
  std::vector<std::string> ScanIds(const std::vector<std::string>& tags) {
    std::vector<std::string> ids = tags;
    if (ids.empty()) {
      ReadPool::Lease lease(&reads);
      Statement& s = lease->Prepare(kTagIds);
      ScopedReset reset(s);
      while (s.Step()) ids.emplace_back(s.ColumnText(0));
    } else {
      std::sort(ids.begin(), ids.end());
      ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
    }
    return ids;
  }

  // Visits (t, JSON text) of the stored fixes of `tag` with from <= t <= to, ordered by t, until
  // `visit` returns false (then returns false). Chunks are read a page at a time; with `hold` false
  // the page's rows are copied and the connection is released before `visit` runs (for visitors
  // that may block, e.g. on a slow export client); with `hold` true `visit` reads the rows in place
  // (for visitors that only copy or parse).
  bool Walk(const std::string& tag, double from, double to, bool hold,
            const std::function<bool(double t, std::string_view json)>& visit) {
    double tail_first = kInf;
    const std::vector<TailEntry> tail = tails.Copy(tag, from, to, &tail_first);
    const double chunk_to = std::min(to, tail_first);
    constexpr int kPageChunks = 64;
    std::vector<std::string> page;
    double last_t0 = 0.0;
    bool first_page = true;
    bool stopped = false;  // `visit` said stop, or the range ended inside a chunk
    // The chunk's fixes in range; false when the walk is over.
    chunk::View view;  // one for every chunk: it keeps its buffer for the decompressed texts
    const auto visit_chunk = [&](std::string_view bytes) {
      if (!view.Parse(bytes)) throw Corrupt("chunk", tag);
      for (std::size_t i = view.LowerBound(from); i < view.size(); ++i) {
        const double t = view.t(i);
        if (t > to || t >= tail_first) return true;  // the next chunks start later still
        if (!visit(t, view.text(i))) {
          stopped = true;
          return false;
        }
      }
      return true;
    };
    while (!stopped && from <= chunk_to) {
      page.clear();
      int rows = 0;
      {
        ReadPool::Lease lease(&reads);
        Statement& s = lease->Prepare(first_page ? kChunksFrom : kChunksAfter);
        ScopedReset reset(s);
        s.Bind(1, std::string_view(tag));
        s.Bind(2, first_page ? from : last_t0);
        s.Bind(3, chunk_to);
        s.Bind(4, kPageChunks);
        while (s.Step()) {
          ++rows;
          last_t0 = s.ColumnDouble(0);
          if (!hold) {
            page.emplace_back(s.ColumnBlob(1));
          } else if (!visit_chunk(s.ColumnBlob(1))) {
            break;
          }
        }
      }
      first_page = false;
      for (const std::string& bytes : page) {
        if (!visit_chunk(bytes)) break;
      }
      if (rows < kPageChunks) break;
    }
    if (stopped) return false;
    core::Fix scratch;
    std::string json;
    for (const TailEntry& e : tail) {
      json.clear();
      AppendRecordJson(tag, e.record, &scratch, &json);
      if (!visit(e.t, json)) return false;
    }
    return true;
  }

  std::string path;
  SqliteOptions options;
  std::unique_ptr<Connection> writer;  // the write connection (also the read-only store's)
  ReadPool reads;
  sqlite_store::Tails tails;
  std::unique_ptr<sqlite_store::WritePath> write;
  std::unique_ptr<sqlite_store::Checkpointer> checkpointer;
};

SqliteTrackStore::SqliteTrackStore(const std::string& path, SqliteOptions options)
    : impl_(std::make_unique<Impl>(path, options)) {
  if (path.empty() || path == ":memory:" || path.rfind("file::memory:", 0) == 0) {
    throw DbError(0, "SqliteTrackStore needs a file path (readers open their own connections)");
  }
  Impl& im = *impl_;
  im.writer = std::make_unique<Connection>(
      path, options.read_only ? Connection::Mode::kReadOnly : Connection::Mode::kReadWriteCreate,
      options.busy_timeout_ms);
  Connection& w = *im.writer;
  if (!options.read_only && w.ReadOnly()) {
    // SQLite opens a file it may not write read-only, without an error: the server would start
    // and accept reports it can never store (the connection stays read-only after a chmod).
    throw DbError(8, "database " + path +
                         " is read-only (the file's permissions, or a read-only mount): it must be "
                         "writable");
  }
  const bool existing = schema::ReadVersion(w) > 0;
  if (existing && options.quick_check) {
    // quick_check skips the index-to-table cross checks of integrity_check: O(N) but fast, and it
    // catches a torn or truncated file before the server writes on top of it.
    const std::string result = w.QueryText("PRAGMA quick_check(1)", "quick_check");
    if (result != "ok") throw DbError(11, "database " + path + " failed quick_check: " + result);
  }
  if (!options.read_only) {
    // WAL: readers do not block the writer; synchronous=NORMAL: a commit is one WAL append with no
    // fsync (durable across a process crash, the last commits may be lost on power loss).
    const std::string mode = w.QueryText("PRAGMA journal_mode = WAL", "set WAL journal");
    if (mode != "wal") throw DbError(0, "database " + path + " refused WAL journal mode: " + mode);
    w.Exec("PRAGMA synchronous = NORMAL", "set synchronous");
  }
  sqlite_store::ApplyReadPragmas(w, options);
  schema::MigrateTo(w, schema::kCurrentVersion);
  im.write = std::make_unique<sqlite_store::WritePath>(path, options, &w, &im.tails);
  im.checkpointer =
      std::make_unique<sqlite_store::Checkpointer>(path, options, &w, &im.write->mutex());
  im.write->SetCheckpointer(im.checkpointer.get());
  im.write->ReplayLog();
  if (!options.read_only && options.checkpoint_pages > 0) im.checkpointer->Start();
}

SqliteTrackStore::~SqliteTrackStore() {
  if (impl_->options.read_only) return;
  impl_->checkpointer->Stop();
  // Seal every tail, so the file holds chunks only after a clean stop. On failure the fixes stay
  // in the log, which the next open replays.
  try {
    impl_->write->Write(nullptr, 0, true);
  } catch (const std::exception&) {
  }
}

const std::string& SqliteTrackStore::path() const { return impl_->path; }

void SqliteTrackStore::Checkpoint() {
  Impl& im = *impl_;
  std::lock_guard<std::mutex> lock(im.write->mutex());
  std::lock_guard<std::mutex> run(im.checkpointer->run_mutex());
  im.writer->Exec("PRAGMA wal_checkpoint(TRUNCATE)", "checkpoint");
}

StoreStats SqliteTrackStore::Stats() const {
  StoreStats out = impl_->checkpointer->stats();
  out.sqlite_memory_bytes = sqlite3_memory_used();
  return out;
}

int SqliteTrackStore::CurrentSchemaVersion() { return schema::kCurrentVersion; }

int SqliteTrackStore::SchemaVersion() {
  ReadPool::Lease lease(&impl_->reads);
  return schema::ReadVersion(lease->conn);
}

void SqliteTrackStore::Write(const WriteBatch* batches, std::size_t count) {
  impl_->write->Write(batches, count, false);
}

void SqliteTrackStore::SealAll() { impl_->write->Write(nullptr, 0, true); }

std::int64_t SqliteTrackStore::DeleteOlderThan(double cutoff, std::int64_t max_rows) {
  return impl_->write->DeleteOlderThan(cutoff, max_rows);
}

TrackPage SqliteTrackStore::Track(const std::string& tag, double from, double to, int limit) {
  if (limit < 1) limit = 1;
  TrackPage page;
  page.points.reserve(static_cast<std::size_t>(std::min(limit, 1 << 16)));
  impl_->Walk(tag, from, to, /*hold=*/true, [&](double t, std::string_view json) {
    if (static_cast<int>(page.points.size()) == limit) {
      page.next = t;
      return false;
    }
    if (!chunk::ParseFixJson(json, &page.points.emplace_back())) throw Corrupt("fix text", tag);
    return true;
  });
  return page;
}

TrackJsonPage SqliteTrackStore::AppendTrackPoints(const std::string& tag, double from, double to,
                                                  int limit, std::string* out) {
  if (limit < 1) limit = 1;
  // About 270 bytes a fix at most; the reserve saves the copies of a growing string (address
  // space only until written).
  out->reserve(out->size() + static_cast<std::size_t>(std::min(limit, 100000)) * 280);
  TrackJsonPage page;
  impl_->Walk(tag, from, to, /*hold=*/true, [&](double t, std::string_view json) {
    if (static_cast<int>(page.points) == limit) {
      page.next = t;
      return false;
    }
    if (page.points > 0) out->push_back(',');
    out->append(json);
    ++page.points;
    return true;
  });
  return page;
}

std::vector<TagRecord> SqliteTrackStore::Tags() {
  std::vector<TagRecord> out;
  {
    ReadPool::Lease lease(&impl_->reads);
    Statement& s = lease->Prepare(kTags);
    ScopedReset reset(s);
    while (s.Step()) out.push_back(ReadTag(s));
  }
  std::lock_guard<std::mutex> lock(impl_->tails.mu);
  for (TagRecord& tag : out) impl_->tails.OverlayLocked(&tag);
  return out;
}

std::optional<TagRecord> SqliteTrackStore::Tag(const std::string& id) {
  std::optional<TagRecord> tag;
  {
    ReadPool::Lease lease(&impl_->reads);
    Statement& s = lease->Prepare(kTag);
    ScopedReset reset(s);
    s.Bind(1, std::string_view(id));
    if (!s.Step()) return std::nullopt;
    tag = ReadTag(s);
  }
  impl_->tails.Overlay(&*tag);
  return tag;
}

std::vector<ItemRecord> SqliteTrackStore::Items() {
  ReadPool::Lease lease(&impl_->reads);
  Statement& s = lease->Prepare(kItems);
  ScopedReset reset(s);
  std::vector<ItemRecord> out;
  while (s.Step()) out.push_back(ReadItem(s));
  return out;
}

std::optional<ItemRecord> SqliteTrackStore::Item(const std::string& tag) {
  ReadPool::Lease lease(&impl_->reads);
  Statement& s = lease->Prepare(kItem);
  ScopedReset reset(s);
  s.Bind(1, std::string_view(tag));
  if (!s.Step()) return std::nullopt;
  return ReadItem(s);
}

std::vector<core::Fix> SqliteTrackStore::LatestFixes() {
  Impl& im = *impl_;
  std::vector<core::Fix> out;
  for (const std::string& tag : im.ScanIds({})) {
    core::Fix fix;
    bool have = im.tails.Latest(tag, &fix);
    if (!have) {
      ReadPool::Lease lease(&im.reads);
      Statement& s = lease->Prepare(kLastChunk);
      ScopedReset reset(s);
      s.Bind(1, std::string_view(tag));
      if (s.Step()) {
        chunk::View view;
        if (!view.Parse(s.ColumnBlob(3)) || view.size() == 0 ||
            !chunk::ParseFixJson(view.text(view.size() - 1), &fix)) {
          throw Corrupt("chunk", tag);
        }
        have = true;
      }
    }
    if (have) out.push_back(std::move(fix));
  }
  return out;
}

std::int64_t SqliteTrackStore::ScanTracks(const std::vector<std::string>& tags, double from,
                                          double to, const FixVisitor& visit) {
  std::int64_t n = 0;
  core::Fix fix;  // reused: its strings keep their capacity
  for (const std::string& tag : impl_->ScanIds(tags)) {
    const bool more =
        impl_->Walk(tag, from, to, /*hold=*/false, [&](double, std::string_view json) {
          if (!chunk::ParseFixJson(json, &fix)) throw Corrupt("fix text", tag);
          ++n;
          return visit(fix);
        });
    if (!more) break;
  }
  return n;
}

std::int64_t SqliteTrackStore::ScanTrackJson(const std::vector<std::string>& tags, double from,
                                             double to, const FixJsonVisitor& visit) {
  std::int64_t n = 0;
  for (const std::string& tag : impl_->ScanIds(tags)) {
    const bool more =
        impl_->Walk(tag, from, to, /*hold=*/false, [&](double, std::string_view json) {
          ++n;
          return visit(json);
        });
    if (!more) break;
  }
  return n;
}

std::int64_t SqliteTrackStore::CountFixes() {
  Impl& im = *impl_;
  const std::int64_t n = im.tails.Count();
  ReadPool::Lease lease(&im.reads);
  Statement& s = lease->Prepare(kCountChunked);
  ScopedReset reset(s);
  return n + (s.Step() ? s.ColumnInt(0) : 0);
}

}  // namespace rtls::db
