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
// WAL checkpoints run on a thread of the store's own with its own connection (CheckpointLoop), so
// a commit is a WAL append and nothing else; their last round holds the writer for a moment so
// that the WAL can start again from its beginning.
#include <sqlite3.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <functional>
#include <limits>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <unordered_map>
#include <unordered_set>
#include <utility>
#include <vector>

#include "core/fix_json.h"
#include "db/schema.h"
#include "db/sqlite.h"
#include "db/track_chunk.h"
#include "db/track_store.h"

namespace rtls::db {
namespace {

using sqlite::Connection;
using sqlite::ScopedReset;
using sqlite::Statement;
using sqlite::Transaction;
using Clock = std::chrono::steady_clock;

constexpr double kInf = std::numeric_limits<double>::infinity();

constexpr const char* kInsertLog = "INSERT INTO track_log (data) VALUES (?1)";
constexpr const char* kDeleteLogBelow = "DELETE FROM track_log WHERE id < ?1";
constexpr const char* kReadLog = "SELECT id, data FROM track_log ORDER BY id";
constexpr const char* kInsertChunk =
    "INSERT INTO track_chunks (tag, t0, t1, n, data) VALUES (?1, ?2, ?3, ?4, ?5)";
constexpr const char* kUpdateChunk =
    "UPDATE track_chunks SET t0 = ?2, t1 = ?3, n = ?4, data = ?5 WHERE id = ?1";
constexpr const char* kDeleteChunk = "DELETE FROM track_chunks WHERE id = ?1";
// The chunk holding or preceding time ?2, and the tag's first and last chunk.
constexpr const char* kChunkAtOrBefore =
    "SELECT id, t0, t1, data FROM track_chunks WHERE tag = ?1 AND t0 <= ?2 ORDER BY t0 DESC LIMIT "
    "1";
constexpr const char* kFirstChunk =
    "SELECT id, t0, t1, data FROM track_chunks WHERE tag = ?1 ORDER BY t0 LIMIT 1";
constexpr const char* kLastChunk =
    "SELECT id, t0, t1, data FROM track_chunks WHERE tag = ?1 ORDER BY t0 DESC LIMIT 1";
constexpr const char* kNextChunkT0 =
    "SELECT t0 FROM track_chunks WHERE tag = ?1 AND t0 > ?2 ORDER BY t0 LIMIT 1";
// The tag's oldest chunk that starts before ?2 (retention).
constexpr const char* kOldestChunkBefore =
    "SELECT id, t0, t1, data FROM track_chunks WHERE tag = ?1 AND t0 < ?2 ORDER BY t0 LIMIT 1";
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
constexpr const char* kUpsertTagSpan =
    "INSERT INTO tags (id, kind, first_seen, last_seen) VALUES (?1, 'unknown', ?2, ?3) "
    "ON CONFLICT (id) DO UPDATE SET "
    "first_seen = min(coalesce(first_seen, excluded.first_seen), excluded.first_seen), "
    "last_seen = max(coalesce(last_seen, excluded.last_seen), excluded.last_seen)";
constexpr const char* kUpsertTagKind =
    "INSERT INTO tags (id, kind) VALUES (?1, ?2) ON CONFLICT (id) DO UPDATE SET kind = "
    "excluded.kind";
constexpr const char* kUpsertItem =
    "INSERT OR REPLACE INTO items (tag, x, y, z, sigma, since, shelf, zone, updated) "
    "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)";
constexpr const char* kInsertRaw =
    "INSERT INTO raw_reports (recv_t, tag, t, type, body) VALUES (?1, ?2, ?3, ?4, ?5)";
constexpr const char* kTagIds = "SELECT id FROM tags ORDER BY id";
constexpr const char* kDeleteOldRaw =
    "DELETE FROM raw_reports WHERE id IN (SELECT id FROM raw_reports WHERE recv_t < ?1 LIMIT ?2)";
constexpr const char* kTags = "SELECT id, kind, first_seen, last_seen FROM tags ORDER BY id";
constexpr const char* kTag = "SELECT id, kind, first_seen, last_seen FROM tags WHERE id = ?1";
constexpr const char* kItems =
    "SELECT tag, x, y, z, sigma, since, shelf, zone, updated FROM items ORDER BY tag";
constexpr const char* kItem =
    "SELECT tag, x, y, z, sigma, since, shelf, zone, updated FROM items WHERE tag = ?1";

double WallClockNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

void BindOptionalText(Statement& s, int i, const std::string& v) {
  if (v.empty()) {
    s.BindNull(i);
  } else {
    s.Bind(i, std::string_view(v));
  }
}

DbError Corrupt(const std::string& what, const std::string& tag) {
  return DbError(11, "database holds a corrupt " + what + " of tag '" + tag + "'");
}

// A fix as one chunk needs it: its time and its JSON text.
struct TimedText {
  double t;
  std::string json;
};

// Sorts by t and keeps the last of equal times (stable: a later entry replaces an earlier one).
void SortUnique(std::vector<TimedText>* v) {
  std::stable_sort(v->begin(), v->end(),
                   [](const TimedText& a, const TimedText& b) { return a.t < b.t; });
  std::size_t out = 0;
  for (std::size_t i = 0; i < v->size(); ++i) {
    if (out > 0 && (*v)[out - 1].t == (*v)[i].t) {
      (*v)[out - 1] = std::move((*v)[i]);
    } else {
      if (out != i) (*v)[out] = std::move((*v)[i]);
      ++out;
    }
  }
  v->resize(out);
}

void AppendChunkTexts(std::string_view bytes, const std::string& tag, std::vector<TimedText>* out) {
  chunk::View view;
  if (!view.Parse(bytes)) throw Corrupt("chunk", tag);
  for (std::size_t i = 0; i < view.size(); ++i) {
    out->push_back(TimedText{view.t(i), std::string(view.text(i))});
  }
}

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
  return item;
}

// A read connection with its prepared statements, kept for the store's life.
struct ReadConnection {
  ReadConnection(const std::string& path, int busy_timeout_ms)
      : conn(path, Connection::Mode::kReadOnly, busy_timeout_ms) {}
  Statement& Prepare(const char* sql) {
    auto it = statements.find(sql);
    if (it == statements.end()) {
      it = statements.emplace(sql, std::make_unique<Statement>(conn, sql)).first;
    }
    return *it->second;
  }
  Connection conn;
  std::unordered_map<const char*, std::unique_ptr<Statement>> statements;  // keyed by the literal
};

}  // namespace

struct SqliteTrackStore::Impl {
  Impl(const std::string& p, SqliteOptions o) : path(p), options(o) {}

  // Borrows a read connection for a scope; a scope without a free one waits for one.
  class Lease {
   public:
    explicit Lease(Impl* impl) : impl_(impl), conn_(impl->AcquireRead()) {}
    ~Lease() { impl_->ReleaseRead(conn_); }
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    ReadConnection& operator*() const { return *conn_; }
    ReadConnection* operator->() const { return conn_; }

   private:
    Impl* impl_;
    ReadConnection* conn_;
  };

  ReadConnection* AcquireRead() {
    std::unique_lock<std::mutex> lock(pool_mu);
    for (;;) {
      if (!free_reads.empty()) {
        ReadConnection* conn = free_reads.back();
        free_reads.pop_back();
        return conn;
      }
      if (static_cast<int>(reads.size()) < std::max(1, options.read_connections)) {
        reads.push_back(std::make_unique<ReadConnection>(path, options.busy_timeout_ms));
        ReadConnection* conn = reads.back().get();
        ApplyReadPragmas(conn->conn);
        return conn;
      }
      pool_cv.wait(lock);
    }
  }

  void ReleaseRead(ReadConnection* conn) {
    {
      std::lock_guard<std::mutex> lock(pool_mu);
      free_reads.push_back(conn);
    }
    pool_cv.notify_one();
  }

  void ApplyReadPragmas(Connection& conn) const {
    const std::string cache = "PRAGMA cache_size = -" + std::to_string(options.cache_kib);
    conn.Exec(cache.c_str(), "set cache size");
    conn.Exec("PRAGMA temp_store = MEMORY", "set temp store");
    const std::string mmap = "PRAGMA mmap_size = " + std::to_string(options.mmap_bytes);
    conn.Exec(mmap.c_str(), "set mmap size");
  }

  // The tags a scan visits: the given ones sorted and without repeats, or every stored tag.
  std::vector<std::string> ScanIds(const std::vector<std::string>& tags) {
    std::vector<std::string> ids = tags;
    if (ids.empty()) {
      Lease lease(this);
      Statement& s = lease->Prepare(kTagIds);
      ScopedReset reset(s);
      while (s.Step()) ids.emplace_back(s.ColumnText(0));
    } else {
      std::sort(ids.begin(), ids.end());
      ids.erase(std::unique(ids.begin(), ids.end()), ids.end());
    }
    return ids;
  }

  // A fix of a tail as a reader copies it.
  struct TailEntry {
    double t;
    std::string record;
  };
  // A tag's fixes not sealed into a chunk yet, as binary records (db/track_chunk.h) in one string
  // behind (t, end) pairs: about 100 bytes a fix, two allocations a tag.
  struct Tail {
    std::string records;
    std::vector<std::pair<double, std::uint32_t>> index;  // ordered by t, no repeated t
    std::int64_t first_log = 0;                           // the log row that holds its oldest entry
    Clock::time_point opened;
    std::uint64_t generation = 0;  // tells a reopened tail from the one open_order names
    int seal_at = 0;               // sealed once it holds this many fixes

    std::size_t size() const { return index.size(); }
    bool empty() const { return index.empty(); }
    double front_t() const { return index.front().first; }
    double back_t() const { return index.back().first; }
    double t(std::size_t i) const { return index[i].first; }
    std::string_view record(std::size_t i) const {
      const std::uint32_t begin = i == 0 ? 0 : index[i - 1].second;
      return std::string_view(records).substr(begin, index[i].second - begin);
    }
    // Appends in order of t; out of order (rare: a late fix inside the tail's span) or at a time
    // already held (it replaces that entry) rebuilds the string.
    void Insert(double t, std::string_view record) {
      if (index.empty() || t > index.back().first) {
        records.append(record);
        index.emplace_back(t, static_cast<std::uint32_t>(records.size()));
        return;
      }
      std::vector<TailEntry> all;
      all.reserve(index.size() + 1);
      bool placed = false;
      for (std::size_t i = 0; i < index.size(); ++i) {
        if (!placed && t <= index[i].first) {
          all.push_back(TailEntry{t, std::string(record)});
          placed = true;
          if (t == index[i].first) continue;  // replaced
        }
        all.push_back(TailEntry{index[i].first, std::string(this->record(i))});
      }
      records.clear();
      index.clear();
      for (const TailEntry& e : all) {
        records.append(e.record);
        index.emplace_back(e.t, static_cast<std::uint32_t>(records.size()));
      }
    }
  };

  // The JSON text of a tail entry (its record re-read).
  void EntryJson(const std::string& tag, std::string_view record, core::Fix* scratch,
                 std::string* out) const {
    std::string_view in(record);
    if (!chunk::ReadRecord(&in, scratch)) throw Corrupt("log record", tag);
    core::AppendFixJson(*scratch, out);
  }

  // A copy of the tail's entries with from <= t <= to, and the tail's first t (infinity when the
  // tag has no tail): chunks are read below it.
  std::vector<TailEntry> CopyTail(const std::string& tag, double from, double to,
                                  double* tail_first) {
    std::vector<TailEntry> out;
    std::lock_guard<std::mutex> lock(tails_mu);
    *tail_first = kInf;
    const auto it = tails.find(tag);
    if (it == tails.end() || it->second.empty()) return out;
    const Tail& tail = it->second;
    *tail_first = tail.front_t();
    for (std::size_t i = 0; i < tail.size(); ++i) {
      if (tail.t(i) >= from && tail.t(i) <= to) {
        out.push_back(TailEntry{tail.t(i), std::string(tail.record(i))});
      }
    }
    return out;
  }

  // Visits (t, JSON text) of the stored fixes of `tag` with from <= t <= to, ordered by t, until
  // `visit` returns false (then returns false). Chunks are read a page at a time; with `hold` false
  // the page's rows are copied and the connection is released before `visit` runs (for visitors
  // that may block, e.g. on a slow export client); with `hold` true `visit` reads the rows in place
  // (for visitors that only copy or parse).
  bool Walk(const std::string& tag, double from, double to, bool hold,
            const std::function<bool(double t, std::string_view json)>& visit) {
    double tail_first = kInf;
    const std::vector<TailEntry> tail = CopyTail(tag, from, to, &tail_first);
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
        Lease lease(this);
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
      EntryJson(tag, e.record, &scratch, &json);
      if (!visit(e.t, json)) return false;
    }
    return true;
  }

  // A tags row widened by what the tag's tail holds (the row has the span up to the last seal).
  void OverlayTail(TagRecord* tag) {
    std::lock_guard<std::mutex> lock(tails_mu);
    OverlayTailLocked(tag);
  }
  void OverlayTailLocked(TagRecord* tag) const {
    const auto it = tails.find(tag->id);
    if (it == tails.end() || it->second.empty()) return;
    const double first = it->second.front_t();
    const double last = it->second.back_t();
    if (tag->first_seen == 0.0 || first < tag->first_seen) tag->first_seen = first;
    tag->last_seen = std::max(tag->last_seen, last);
  }

  // ---- the writer's side (under write_mu) ----

  void PrepareWriteStatements() {
    Connection& w = *writer;
    for (const char* sql :
         {kInsertLog, kDeleteLogBelow, kInsertChunk, kUpdateChunk, kDeleteChunk, kChunkAtOrBefore,
          kFirstChunk, kLastChunk, kNextChunkT0, kOldestChunkBefore, kUpsertTagSpan, kUpsertTagKind,
          kUpsertItem, kInsertRaw, kTagIds, kDeleteOldRaw}) {
      write_statements.emplace(sql, std::make_unique<Statement>(w, sql));
    }
  }
  Statement& W(const char* sql) { return *write_statements.at(sql); }

  // What the writer knows of a tag: one lookup a fix.
  struct WriterTag {
    double last_t1 = -kInf;  // t1 of its last chunk (-infinity: none) ...
    bool t1_loaded = false;  // ... once read from the file
    bool known = false;      // it has a tags row
    Tail* tail = nullptr;    // its entry in `tails` (node pointers are stable), null when none
    int seal = -1;           // its index in the running Write's seals, -1 when not sealed
    bool had_tail = false;   // a tail was opened for it since the store was opened
  };

  // How many fixes a new tail of `tag` holds before it is sealed: chunk_fixes, except for the
  // tag's first tail since the open, which seals at a count between chunk_fixes / 2 and
  // chunk_fixes taken from a hash of the tag. Tags that start together (a server start, a fleet
  // switched on) and report at one rate would otherwise all seal in the same transaction, for
  // ever: at 2 000 tags x 10 Hz one write in 64 sealed ~1 000 chunks and took 80-230 ms (ingest
  // answered 503: rows late past the flush interval); spread, each write seals a few.
  int SealAt(const std::string& tag, WriterTag* w) const {
    const int n = std::max(1, options.chunk_fixes);
    if (w->had_tail) return n;
    w->had_tail = true;
    const int lo = std::max(1, (n + 1) / 2);
    return lo +
           static_cast<int>(std::hash<std::string>{}(tag) % static_cast<std::size_t>(n - lo + 1));
  }

  double LastT1(WriterTag& w, const std::string& tag) {
    if (!w.t1_loaded) {
      Statement& s = W(kLastChunk);
      ScopedReset reset(s);
      s.Bind(1, std::string_view(tag));
      w.last_t1 = s.Step() ? s.ColumnDouble(2) : -kInf;
      w.t1_loaded = true;
    }
    return w.last_t1;
  }

  // Inserts what `builder` holds as a chunk of `tag`.
  void InsertBuilt(const std::string& tag) {
    Statement& s = W(kInsertChunk);
    ScopedReset reset(s);
    s.Bind(1, std::string_view(tag));
    StepBuilt(s);
  }

  // Binds what `builder` holds as ?2 t0, ?3 t1, ?4 n, ?5 data (?1 is the caller's) and runs `s`.
  void StepBuilt(Statement& s) {
    s.Bind(2, builder.first_t());
    s.Bind(3, builder.last_t());
    s.Bind(4, static_cast<std::int64_t>(builder.size()));
    s.BindBlob(5, builder.Finish());
    s.Step();
  }

  void Build(const std::vector<TimedText>& fixes, std::size_t begin, std::size_t end) {
    builder.Clear();
    for (std::size_t i = begin; i < end; ++i) builder.Add(fixes[i].t, fixes[i].json);
  }

  void InsertChunk(const std::string& tag, const std::vector<TimedText>& fixes, std::size_t begin,
                   std::size_t end) {
    Build(fixes, begin, end);
    InsertBuilt(tag);
  }

  void UpdateChunk(std::int64_t id, const std::vector<TimedText>& fixes, std::size_t begin,
                   std::size_t end) {
    Build(fixes, begin, end);
    Statement& s = W(kUpdateChunk);
    ScopedReset reset(s);
    s.Bind(1, id);
    StepBuilt(s);
  }

  // Rewrites chunk `id` as `fixes` (sorted, unique), split into pieces of chunk_fixes when it grew
  // past four of them (a long replay of late data into one gap).
  void RewriteChunk(const std::string& tag, std::int64_t id, const std::vector<TimedText>& fixes) {
    const std::size_t piece = static_cast<std::size_t>(std::max(1, options.chunk_fixes));
    if (fixes.size() <= 4 * piece) {
      UpdateChunk(id, fixes, 0, fixes.size());
      return;
    }
    UpdateChunk(id, fixes, 0, piece);
    for (std::size_t b = piece; b < fixes.size(); b += piece) {
      InsertChunk(tag, fixes, b, std::min(fixes.size(), b + piece));
    }
  }

  // Merges fixes at or before the tag's last chunk end into the chunks (sorted by t; each goes into
  // the chunk that holds or precedes its time, or the first chunk). Keeps chunks disjoint.
  void MergeLate(const std::string& tag, std::vector<const core::Fix*>& late) {
    std::stable_sort(late.begin(), late.end(),
                     [](const core::Fix* a, const core::Fix* b) { return a->t < b->t; });
    std::vector<TimedText> merged;
    std::size_t i = 0;
    while (i < late.size()) {
      std::int64_t id = 0;
      double t0 = 0.0;
      bool found = false;
      merged.clear();
      for (const char* sql : {kChunkAtOrBefore, kFirstChunk}) {
        Statement& s = W(sql);
        ScopedReset reset(s);
        s.Bind(1, std::string_view(tag));
        if (sql == kChunkAtOrBefore) s.Bind(2, late[i]->t);
        if (s.Step()) {
          id = s.ColumnInt(0);
          t0 = s.ColumnDouble(1);
          AppendChunkTexts(s.ColumnBlob(3), tag, &merged);
          found = true;
          break;
        }
      }
      double next_t0 = kInf;
      if (found) {
        Statement& s = W(kNextChunkT0);
        ScopedReset reset(s);
        s.Bind(1, std::string_view(tag));
        s.Bind(2, t0);
        if (s.Step()) next_t0 = s.ColumnDouble(0);
      }
      for (; i < late.size() && late[i]->t < next_t0; ++i) {
        merged.push_back(TimedText{late[i]->t, std::string()});
        core::AppendFixJson(*late[i], &merged.back().json);
      }
      SortUnique(&merged);
      if (found) {
        RewriteChunk(tag, id, merged);
      } else {  // retention removed every chunk of the tag
        const std::size_t piece = static_cast<std::size_t>(std::max(1, options.chunk_fixes));
        for (std::size_t b = 0; b < merged.size(); b += piece) {
          InsertChunk(tag, merged, b, std::min(merged.size(), b + piece));
        }
      }
    }
  }

  struct Span {
    double first = kInf;
    double last = -kInf;
    void Add(double t) {
      first = std::min(first, t);
      last = std::max(last, t);
    }
  };

  // One transaction: the batches' rows, the tails due for sealing (every tail when `seal_all`, and
  // those holding a fix older than `seal_older_than`), late fixes merged, the log trimmed. Memory
  // (tails, caches) changes only after the commit.
  void WriteImpl(const WriteBatch* batches, std::size_t count, bool seal_all,
                 double seal_older_than = -kInf) {
    AwaitCheckpointHold();
    std::lock_guard<std::mutex> lock(write_mu);
    const Clock::time_point now = Clock::now();
    const auto max_age = std::chrono::duration_cast<Clock::duration>(
        std::chrono::duration<double>(std::max(0.0, options.chunk_max_age_s)));

    // 1. Tails to seal: full ones, and the oldest while they are too old.
    struct Seal {
      const std::string* tag;
      const Tail* tail;
      std::vector<const core::Fix*> extra;  // this Write's fixes inside the tail's time range
    };
    std::vector<Seal> seals;
    std::vector<WriterTag*> sealing;  // their WriterTag, whose `seal` is reset on the way out
    struct ResetSeals {
      std::vector<WriterTag*>* tags;
      ~ResetSeals() {
        for (WriterTag* w : *tags) w->seal = -1;
      }
    } reset_seals{&sealing};
    const auto add_seal = [&](const std::string& tag) {
      const auto it = tails.find(tag);
      if (it == tails.end() || it->second.empty()) return;
      WriterTag& w = wtags[tag];
      if (w.seal >= 0) return;
      w.seal = static_cast<int>(seals.size());
      sealing.push_back(&w);
      seals.push_back(Seal{&it->first, &it->second, {}});
    };
    if (seal_all) {
      for (const auto& [tag, tail] : tails) add_seal(tag);
    } else {
      for (const std::string& tag : full) add_seal(tag);
      if (seal_older_than > -kInf) {
        for (const auto& [tag, tail] : tails) {
          if (!tail.empty() && tail.front_t() < seal_older_than) add_seal(tag);
        }
      }
      for (const auto& [generation, tag] : open_order) {
        const auto it = tails.find(tag);
        if (it == tails.end() || it->second.generation != generation) continue;  // sealed since
        if (now - it->second.opened < max_age) break;
        add_seal(tag);
      }
    }

    // 2. Each fix goes to the log and its tail, into a tail being sealed, or (late) into a chunk.
    log_buf.clear();
    struct Fresh {
      const core::Fix* fix;
      WriterTag* w;
      std::size_t begin, end;  // its record in log_buf
    };
    std::vector<Fresh> fresh;
    std::map<std::string, std::vector<const core::Fix*>> late;
    std::map<std::string_view, Span> spans;  // tags rows to widen: new tags, sealed, late
    for (std::size_t b = 0; b < count; ++b) {
      for (const core::Fix& f : batches[b].fixes) {
        if (!std::isfinite(f.t)) continue;  // cannot be ordered or asked for; the codec refuses it
        WriterTag& w = wtags[f.tag];
        if (f.t <= LastT1(w, f.tag)) {
          late[f.tag].push_back(&f);
          spans[f.tag].Add(f.t);
          continue;
        }
        if (w.seal >= 0 && f.t <= seals[static_cast<std::size_t>(w.seal)].tail->back_t()) {
          seals[static_cast<std::size_t>(w.seal)].extra.push_back(&f);
          continue;
        }
        const std::size_t begin = log_buf.size();
        chunk::AppendRecord(f, &log_buf);
        fresh.push_back(Fresh{&f, &w, begin, log_buf.size()});
        if (!w.known) spans[f.tag].Add(f.t);
      }
    }

    Transaction tx(*writer);
    std::int64_t log_id = 0;
    if (!fresh.empty()) {
      Statement& s = W(kInsertLog);
      ScopedReset reset(s);
      s.BindBlob(1, log_buf);
      s.Step();
      log_id = writer->LastInsertRowid();
    }
    const double wall = WallClockNow();
    for (std::size_t b = 0; b < count; ++b) {
      const WriteBatch& batch = batches[b];
      for (const TagRecord& tag : batch.tags) {
        Statement& s = W(kUpsertTagKind);
        ScopedReset reset(s);
        s.Bind(1, std::string_view(tag.id));
        s.Bind(2, std::string_view(tag.kind.empty() ? std::string_view("unknown") : tag.kind));
        s.Step();
      }
      for (const ItemRecord& item : batch.items) {
        Statement& s = W(kUpsertItem);
        ScopedReset reset(s);
        s.Bind(1, std::string_view(item.tag));
        s.Bind(2, item.pos.x());
        s.Bind(3, item.pos.y());
        s.Bind(4, item.pos.z());
        s.Bind(5, item.sigma);
        s.Bind(6, item.since);
        BindOptionalText(s, 7, item.shelf);
        BindOptionalText(s, 8, item.zone);
        s.Bind(9, item.updated);
        s.Step();
      }
      const double recv_t = batch.recv_t != 0.0 ? batch.recv_t : wall;
      for (const RawReport& raw : batch.raw) {
        Statement& s = W(kInsertRaw);
        ScopedReset reset(s);
        s.Bind(1, raw.recv_t != 0.0 ? raw.recv_t : recv_t);
        s.Bind(2, std::string_view(raw.tag));
        s.Bind(3, raw.t);
        s.Bind(4, std::string_view(raw.type));
        s.Bind(5, std::string_view(raw.body));
        s.Step();
      }
    }

    // 3. Seal: the tail's records as JSON texts, with this Write's fixes of its time range.
    std::vector<TimedText> texts;
    core::Fix scratch;
    std::vector<std::pair<const std::string*, double>> sealed_t1;
    for (const Seal& seal : seals) {
      const Tail& tail = *seal.tail;
      double first = 0.0, last = 0.0;
      if (seal.extra.empty()) {  // the usual case: the tail's records in order, one text buffer
        builder.Clear();
        for (std::size_t i = 0; i < tail.size(); ++i) {
          json_buf.clear();
          EntryJson(*seal.tag, tail.record(i), &scratch, &json_buf);
          builder.Add(tail.t(i), json_buf);
        }
        first = builder.first_t();
        last = builder.last_t();
        InsertBuilt(*seal.tag);
      } else {
        texts.clear();
        for (std::size_t i = 0; i < tail.size(); ++i) {
          texts.push_back(TimedText{tail.t(i), std::string()});
          EntryJson(*seal.tag, tail.record(i), &scratch, &texts.back().json);
        }
        for (const core::Fix* f : seal.extra) {
          texts.push_back(TimedText{f->t, std::string()});
          core::AppendFixJson(*f, &texts.back().json);
        }
        SortUnique(&texts);
        first = texts.front().t;
        last = texts.back().t;
        InsertChunk(*seal.tag, texts, 0, texts.size());
      }
      spans[*seal.tag].Add(first);
      spans[*seal.tag].Add(last);
      sealed_t1.emplace_back(seal.tag, last);
    }
    for (auto& [tag, fixes] : late) MergeLate(tag, fixes);
    for (const auto& [tag, span] : spans) {
      Statement& s = W(kUpsertTagSpan);
      ScopedReset reset(s);
      s.Bind(1, tag);
      s.Bind(2, span.first);
      s.Bind(3, span.last);
      s.Step();
    }

    // 4. The log rows no open tail needs: those below the oldest open tail's first row.
    std::int64_t keep = fresh.empty() ? std::numeric_limits<std::int64_t>::max() : log_id;
    for (const auto& [generation, tag] : open_order) {
      const auto it = tails.find(tag);
      if (it == tails.end() || it->second.generation != generation) continue;
      if (wtags[tag].seal >= 0) continue;
      keep = std::min(keep, it->second.first_log);
      break;  // open_order is in order of first_log
    }
    if (keep > log_floor) {
      Statement& s = W(kDeleteLogBelow);
      ScopedReset reset(s);
      s.Bind(1, keep);
      s.Step();
    }
    tx.Commit();

    // 5. Memory follows the commit.
    if (keep > log_floor) log_floor = keep;
    std::lock_guard<std::mutex> tails_lock(tails_mu);
    // Before the erase below: the keys of `spans` are views of the sealed tails' names.
    for (const auto& [tag, span] : spans) wtags[std::string(tag)].known = true;
    for (const auto& [tag, t1] : sealed_t1) {
      const std::string id = *tag;  // *tag lives in the map entry erased next
      WriterTag& w = wtags[id];
      w.last_t1 = t1;  // later than any chunk of the tag before (the invariant)
      w.t1_loaded = true;
      w.tail = nullptr;
      full.erase(id);
      tails.erase(id);
    }
    for (const Fresh& fr : fresh) {
      AppendToTail(fr.fix->tag, fr.fix->t, fr.w,
                   std::string_view(log_buf).substr(fr.begin, fr.end - fr.begin), log_id, now);
    }
    while (!open_order.empty()) {  // drop the names of sealed tails from the front
      const auto it = tails.find(open_order.front().second);
      if (it != tails.end() && it->second.generation == open_order.front().first) break;
      open_order.pop_front();
    }
  }

  // Adds a fix's record (held in log row `log_id`) to its tag's tail, opening one. Under tails_mu.
  void AppendToTail(const std::string& tag, double t, WriterTag* w, std::string_view record,
                    std::int64_t log_id, Clock::time_point now) {
    if (w->tail == nullptr) w->tail = &tails.try_emplace(tag).first->second;
    Tail& tail = *w->tail;
    if (tail.empty()) {
      tail.first_log = log_id;
      tail.opened = now;
      tail.generation = ++generations;
      tail.seal_at = SealAt(tag, w);
      open_order.emplace_back(tail.generation, tag);
    }
    tail.Insert(t, record);
    if (static_cast<int>(tail.size()) >= tail.seal_at) full.insert(tag);
    w->known = true;
  }

  // Open: the log rows into the tails (fixes a chunk already holds are skipped).
  void ReplayLog() {
    Statement s(*writer, kReadLog);
    ScopedReset reset(s);
    const Clock::time_point now = Clock::now();
    core::Fix fix;
    std::lock_guard<std::mutex> lock(tails_mu);
    while (s.Step()) {
      const std::int64_t id = s.ColumnInt(0);
      if (log_floor == 0) log_floor = id;
      std::string_view in = s.ColumnBlob(1);
      while (!in.empty()) {
        const std::string_view before = in;
        if (!chunk::ReadRecord(&in, &fix)) {
          throw DbError(
              11, "database " + path + " holds a corrupt track_log row " + std::to_string(id));
        }
        WriterTag& w = wtags[fix.tag];
        if (fix.t <= LastT1(w, fix.tag)) {
          w.known = true;
          continue;
        }
        AppendToTail(fix.tag, fix.t, &w, before.substr(0, before.size() - in.size()), id, now);
      }
    }
  }

  std::string path;
  SqliteOptions options;

  std::mutex write_mu;  // Write / DeleteOlderThan: one at a time even if misused
  std::unique_ptr<Connection> writer;
  std::unordered_map<const char*, std::unique_ptr<Statement>> write_statements;
  // The writer's own state (under write_mu): what it knows of the file.
  std::unordered_map<std::string, WriterTag> wtags;
  std::unordered_set<std::string> full;                          // tails holding chunk_fixes fixes
  std::deque<std::pair<std::uint64_t, std::string>> open_order;  // tails by age (generation, tag)
  std::uint64_t generations = 0;
  std::int64_t log_floor = 0;  // every log row below this is deleted
  std::string log_buf;
  std::string json_buf;  // one fix's text at sealing (its capacity kept)
  chunk::Builder builder;

  // The tails: changed by the writer under tails_mu; readers copy under it.
  mutable std::mutex tails_mu;
  std::unordered_map<std::string, Tail> tails;

  std::mutex pool_mu;
  std::condition_variable pool_cv;
  std::vector<std::unique_ptr<ReadConnection>> reads;
  std::vector<ReadConnection*> free_reads;

  // ---- WAL checkpoints on a thread of their own (options.checkpoint_pages > 0) ----

  // SQLite calls this after each of the writer's commits (in the writer's thread) with the WAL's
  // length in pages; installing it turns SQLite's auto-checkpoint off for the connection.
  static int OnWalCommit(void* arg, sqlite3* /*db*/, const char* /*schema*/, int pages) {
    Impl& im = *static_cast<Impl*>(arg);
    bool wake = false;
    {
      std::lock_guard<std::mutex> lock(im.ckpt_mu);
      im.stats.wal_pages = pages;
      wake = pages >= im.options.checkpoint_pages && !im.ckpt_wanted;
      if (wake) im.ckpt_wanted = true;
    }
    if (wake) im.ckpt_cv.notify_all();
    return SQLITE_OK;
  }

  void StartCheckpointer() {
    ckpt_conn =
        std::make_unique<Connection>(path, Connection::Mode::kReadWrite, options.busy_timeout_ms);
    // A connection opens the file (and learns it is in WAL mode) on its first read; until then a
    // checkpoint on it does nothing.
    ckpt_conn->QueryInt("PRAGMA schema_version", "open the checkpoint connection");
    sqlite3_wal_hook(writer->get(), &Impl::OnWalCommit, this);
    checkpointer = std::thread([this] { CheckpointLoop(); });
  }

  // A write waits here (before write_mu) while a checkpoint's last round holds the writer.
  void AwaitCheckpointHold() {
    std::unique_lock<std::mutex> lock(ckpt_mu);
    ckpt_cv.wait(lock, [this] { return !ckpt_hold; });
  }

  void StopCheckpointer() {
    if (!checkpointer.joinable()) return;
    {
      std::lock_guard<std::mutex> lock(ckpt_mu);
      ckpt_stop = true;
    }
    ckpt_cv.notify_all();
    checkpointer.join();
  }

  // One PASSIVE checkpoint: copies what is committed, without waiting for anyone. Returns false
  // when it failed (counted, as a full disk or an I/O error would be; the next commit past
  // checkpoint_pages tries again, and the WAL keeps every page meanwhile).
  bool CheckpointRound(int* wal, int* copied) {
    std::lock_guard<std::mutex> run(ckpt_run_mu);
    const int rc = sqlite3_wal_checkpoint_v2(ckpt_conn->get(), nullptr, SQLITE_CHECKPOINT_PASSIVE,
                                             wal, copied);
    std::lock_guard<std::mutex> lock(ckpt_mu);
    stats.checkpoints += 1;
    // SQLITE_BUSY: another process's connection checkpoints (a sqlite3 shell closing): not ours.
    if (rc != SQLITE_OK && rc != SQLITE_BUSY) stats.checkpoint_errors += 1;
    return rc == SQLITE_OK;
  }

  void CheckpointLoop() {
    for (;;) {
      {
        std::unique_lock<std::mutex> lock(ckpt_mu);
        ckpt_cv.wait(lock, [this] { return ckpt_stop || ckpt_wanted; });
        if (ckpt_stop) return;
      }
      const Clock::time_point start = Clock::now();
      int wal = 0, copied = 0;
      // The writer commits while a round runs: rounds until little is left (each copies what
      // was committed during the one before) ...
      const auto behind = [&] {
        std::lock_guard<std::mutex> lock(ckpt_mu);
        return stats.wal_pages - copied;  // pages committed since the round's start
      };
      bool ok = CheckpointRound(&wal, &copied);
      for (int i = 0; ok && i < 4 && behind() > options.checkpoint_pages / 4; ++i) {
        ok = CheckpointRound(&wal, &copied);
      }
      double held_ms = 0.0;
      if (ok) {
        // ... then the rest with the writer held between two writes: the checkpoint completes,
        // and the next write starts the WAL again from its beginning. (The flag, not write_mu
        // alone: a writer that writes back to back would take the mutex again at once.)
        {
          std::lock_guard<std::mutex> lock(ckpt_mu);
          ckpt_hold = true;
        }
        {
          std::lock_guard<std::mutex> hold(write_mu);
          const Clock::time_point held = Clock::now();
          CheckpointRound(&wal, &copied);
          held_ms = std::chrono::duration<double, std::milli>(Clock::now() - held).count();
        }
        {
          std::lock_guard<std::mutex> lock(ckpt_mu);
          ckpt_hold = false;
        }
        ckpt_cv.notify_all();
      }
      const double ms = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
      std::lock_guard<std::mutex> lock(ckpt_mu);
      ckpt_wanted = false;
      stats.checkpoint_last_ms = ms;
      stats.checkpoint_max_ms = std::max(stats.checkpoint_max_ms, ms);
      stats.writer_held_max_ms = std::max(stats.writer_held_max_ms, held_ms);
    }
  }

  std::unique_ptr<Connection> ckpt_conn;  // the checkpointer's own connection
  std::mutex ckpt_run_mu;                 // one checkpoint at a time (the thread's, Checkpoint())
  mutable std::mutex ckpt_mu;             // the fields below
  std::condition_variable ckpt_cv;
  bool ckpt_wanted = false;
  bool ckpt_hold = false;  // the last round runs: writes wait
  bool ckpt_stop = false;
  StoreStats stats;
  std::thread checkpointer;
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
  im.ApplyReadPragmas(w);
  schema::MigrateTo(w, schema::kCurrentVersion);
  im.PrepareWriteStatements();
  {
    std::lock_guard<std::mutex> lock(im.write_mu);
    im.ReplayLog();
  }
  if (!options.read_only && options.checkpoint_pages > 0) im.StartCheckpointer();
}

SqliteTrackStore::~SqliteTrackStore() {
  if (impl_->options.read_only) return;
  impl_->StopCheckpointer();
  // Seal every tail, so the file holds chunks only after a clean stop. On failure the fixes stay
  // in the log, which the next open replays.
  try {
    impl_->WriteImpl(nullptr, 0, true);
  } catch (const std::exception&) {
  }
}

const std::string& SqliteTrackStore::path() const { return impl_->path; }

void SqliteTrackStore::Checkpoint() {
  Impl& im = *impl_;
  std::lock_guard<std::mutex> lock(im.write_mu);
  std::lock_guard<std::mutex> run(im.ckpt_run_mu);
  im.writer->Exec("PRAGMA wal_checkpoint(TRUNCATE)", "checkpoint");
}

StoreStats SqliteTrackStore::Stats() const {
  StoreStats out;
  {
    std::lock_guard<std::mutex> lock(impl_->ckpt_mu);
    out = impl_->stats;
  }
  out.sqlite_memory_bytes = sqlite3_memory_used();
  return out;
}

int SqliteTrackStore::CurrentSchemaVersion() { return schema::kCurrentVersion; }

int SqliteTrackStore::SchemaVersion() {
  Impl::Lease lease(impl_.get());
  return schema::ReadVersion(lease->conn);
}

void SqliteTrackStore::Write(const WriteBatch* batches, std::size_t count) {
  impl_->WriteImpl(batches, count, false);
}

void SqliteTrackStore::SealAll() { impl_->WriteImpl(nullptr, 0, true); }

std::int64_t SqliteTrackStore::DeleteOlderThan(double cutoff, std::int64_t max_rows) {
  Impl& im = *impl_;
  if (max_rows <= 0) return 0;
  // Tails holding old fixes (late data, a replay) are sealed first, so retention sees only chunks.
  im.WriteImpl(nullptr, 0, false, cutoff);
  std::lock_guard<std::mutex> lock(im.write_mu);
  Transaction tx(*im.writer);
  std::vector<std::string> tags;
  {
    Statement& s = im.W(kTagIds);
    ScopedReset reset(s);
    while (s.Step()) tags.emplace_back(s.ColumnText(0));
  }
  // Per tag, its oldest chunks: whole ones deleted, the one across the cutoff (or the one the row
  // budget ends in) rewritten without its old fixes.
  std::int64_t deleted = 0;
  std::vector<TimedText> texts;
  for (const std::string& tag : tags) {
    while (deleted < max_rows) {
      Statement& s = im.W(kOldestChunkBefore);
      ScopedReset reset(s);
      s.Bind(1, std::string_view(tag));
      s.Bind(2, cutoff);
      if (!s.Step()) break;
      const std::int64_t id = s.ColumnInt(0);
      chunk::View view;
      const std::string_view bytes = s.ColumnBlob(3);
      if (!view.Parse(bytes)) throw Corrupt("chunk", tag);
      const std::size_t old =
          std::min(view.LowerBound(cutoff), static_cast<std::size_t>(max_rows - deleted));
      if (old == view.size()) {
        Statement& d = im.W(kDeleteChunk);
        ScopedReset reset_d(d);
        d.Bind(1, id);
        d.Step();
      } else {
        texts.clear();
        for (std::size_t i = old; i < view.size(); ++i) {
          texts.push_back(TimedText{view.t(i), std::string(view.text(i))});
        }
        s.Reset();  // done with its row before the update
        im.UpdateChunk(id, texts, 0, texts.size());
      }
      deleted += static_cast<std::int64_t>(old);
      if (old < view.size()) break;  // the rest of this tag is newer, or the budget is spent
    }
    if (deleted >= max_rows) break;
  }
  if (deleted < max_rows) {
    Statement& s = im.W(kDeleteOldRaw);
    ScopedReset reset(s);
    s.Bind(1, cutoff);
    s.Bind(2, max_rows - deleted);
    s.Step();
    deleted += im.writer->Changes();
  }
  tx.Commit();
  for (auto& [tag, w] : im.wtags) w.t1_loaded = false;  // a tag may have lost its last chunk
  return deleted;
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
    Impl::Lease lease(impl_.get());
    Statement& s = lease->Prepare(kTags);
    ScopedReset reset(s);
    while (s.Step()) out.push_back(ReadTag(s));
  }
  std::lock_guard<std::mutex> lock(impl_->tails_mu);
  for (TagRecord& tag : out) impl_->OverlayTailLocked(&tag);
  return out;
}

std::optional<TagRecord> SqliteTrackStore::Tag(const std::string& id) {
  std::optional<TagRecord> tag;
  {
    Impl::Lease lease(impl_.get());
    Statement& s = lease->Prepare(kTag);
    ScopedReset reset(s);
    s.Bind(1, std::string_view(id));
    if (!s.Step()) return std::nullopt;
    tag = ReadTag(s);
  }
  impl_->OverlayTail(&*tag);
  return tag;
}

std::vector<ItemRecord> SqliteTrackStore::Items() {
  Impl::Lease lease(impl_.get());
  Statement& s = lease->Prepare(kItems);
  ScopedReset reset(s);
  std::vector<ItemRecord> out;
  while (s.Step()) out.push_back(ReadItem(s));
  return out;
}

std::optional<ItemRecord> SqliteTrackStore::Item(const std::string& tag) {
  Impl::Lease lease(impl_.get());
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
    bool have = false;
    {
      std::lock_guard<std::mutex> lock(im.tails_mu);
      const auto it = im.tails.find(tag);
      if (it != im.tails.end() && !it->second.empty()) {
        std::string_view in(it->second.record(it->second.size() - 1));
        if (!chunk::ReadRecord(&in, &fix)) throw Corrupt("log record", tag);
        have = true;
      }
    }
    if (!have) {
      Impl::Lease lease(&im);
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
  std::int64_t n = 0;
  {
    std::lock_guard<std::mutex> lock(im.tails_mu);
    for (const auto& [tag, tail] : im.tails) n += static_cast<std::int64_t>(tail.size());
  }
  Impl::Lease lease(&im);
  Statement& s = lease->Prepare(kCountChunked);
  ScopedReset reset(s);
  return n + (s.Step() ? s.ColumnInt(0) : 0);
}

}  // namespace rtls::db
