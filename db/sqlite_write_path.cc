#include "db/sqlite_write_path.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <functional>
#include <limits>
#include <map>
#include <string_view>
#include <vector>

#include "db/track_chunk.h"
#include "db/wall_clock.h"

namespace rtls::db::sqlite_store {
namespace {

using sqlite::Connection;
using sqlite::ScopedReset;
using sqlite::Statement;
using sqlite::Transaction;

constexpr const char* kInsertLog = "INSERT INTO track_log (data) VALUES (?1)";
constexpr const char* kDeleteLogBelow = "DELETE FROM track_log WHERE id < ?1";
constexpr const char* kReadLog = "SELECT id, data FROM track_log ORDER BY id";
constexpr const char* kUpsertTagSpan =
    "INSERT INTO tags (id, kind, first_seen, last_seen) VALUES (?1, 'unknown', ?2, ?3) "
    "ON CONFLICT (id) DO UPDATE SET "
    "first_seen = min(coalesce(first_seen, excluded.first_seen), excluded.first_seen), "
    "last_seen = max(coalesce(last_seen, excluded.last_seen), excluded.last_seen)";
constexpr const char* kUpsertTagKind =
    "INSERT INTO tags (id, kind) VALUES (?1, ?2) ON CONFLICT (id) DO UPDATE SET kind = "
    "excluded.kind";
constexpr const char* kUpsertItem =
    "INSERT OR REPLACE INTO items (tag, x, y, z, sigma, since, shelf, zone, updated, state, level) "
    "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)";
constexpr const char* kInsertRaw =
    "INSERT INTO raw_reports (recv_t, tag, t, type, body) VALUES (?1, ?2, ?3, ?4, ?5)";
constexpr const char* kTagIds = "SELECT id FROM tags ORDER BY id";
constexpr const char* kDeleteOldRaw =
    "DELETE FROM raw_reports WHERE id IN (SELECT id FROM raw_reports WHERE recv_t < ?1 LIMIT ?2)";

void BindOptionalText(Statement& s, int i, const std::string& v) {
  if (v.empty()) {
    s.BindNull(i);
  } else {
    s.Bind(i, std::string_view(v));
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

}  // namespace

WritePath::WritePath(std::string path, const SqliteOptions& options, Connection* writer,
                     Tails* tails)
    : path_(std::move(path)),
      options_(options),
      writer_(writer),
      tails_(tails),
      chunks_(writer, options.chunk_fixes) {
  for (const char* sql : {kInsertLog, kDeleteLogBelow, kUpsertTagSpan, kUpsertTagKind, kUpsertItem,
                          kInsertRaw, kTagIds, kDeleteOldRaw}) {
    statements_.emplace(sql, std::make_unique<Statement>(*writer, sql));
  }
}

// How many fixes a new tail of `tag` holds before it is sealed: chunk_fixes, except for the
// tag's first tail since the open, which seals at a count between chunk_fixes / 2 and
// chunk_fixes taken from a hash of the tag. Tags that start together (a server start, a fleet
// switched on) and report at one rate would otherwise all seal in the same transaction, for
// ever: at 2 000 tags x 10 Hz one write in 64 sealed ~1 000 chunks and took 80-230 ms (ingest
// answered 503: rows late past the flush interval); spread, each write seals a few.
int WritePath::SealAt(const std::string& tag, WriterTag* w) const {
  const int n = std::max(1, options_.chunk_fixes);
  if (w->had_tail) return n;
  w->had_tail = true;
  const int lo = std::max(1, (n + 1) / 2);
  return lo +
         static_cast<int>(std::hash<std::string>{}(tag) % static_cast<std::size_t>(n - lo + 1));
}

double WritePath::LastT1(WriterTag& w, const std::string& tag) {
  if (!w.t1_loaded) {
    w.last_t1 = chunks_.LastT1(tag);
    w.t1_loaded = true;
  }
  return w.last_t1;
}

void WritePath::Write(const WriteBatch* batches, std::size_t count, bool seal_all,
                      double seal_older_than) {
  if (checkpointer_ != nullptr) checkpointer_->AwaitHold();
  std::lock_guard<std::mutex> lock(mu_);
  const Clock::time_point now = Clock::now();
  const auto max_age = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double>(std::max(0.0, options_.chunk_max_age_s)));
  auto& tails = tails_->map;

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
    WriterTag& w = wtags_[tag];
    if (w.seal >= 0) return;
    w.seal = static_cast<int>(seals.size());
    sealing.push_back(&w);
    seals.push_back(Seal{&it->first, &it->second, {}});
  };
  if (seal_all) {
    for (const auto& [tag, tail] : tails) add_seal(tag);
  } else {
    for (const std::string& tag : full_) add_seal(tag);
    if (seal_older_than > -kInf) {
      for (const auto& [tag, tail] : tails) {
        if (!tail.empty() && tail.front_t() < seal_older_than) add_seal(tag);
      }
    }
    for (const auto& [generation, tag] : open_order_) {
      const auto it = tails.find(tag);
      if (it == tails.end() || it->second.generation != generation) continue;  // sealed since
      if (now - it->second.opened < max_age) break;
      add_seal(tag);
    }
  }

  // 2. Each fix goes to the log and its tail, into a tail being sealed, or (late) into a chunk.
  log_buf_.clear();
  struct Fresh {
    const core::Fix* fix;
    WriterTag* w;
    std::size_t begin, end;  // its record in log_buf_
  };
  std::vector<Fresh> fresh;
  std::map<std::string, std::vector<const core::Fix*>> late;
  std::map<std::string_view, Span> spans;  // tags rows to widen: new tags, sealed, late
  for (std::size_t b = 0; b < count; ++b) {
    for (const core::Fix& f : batches[b].fixes) {
      if (!std::isfinite(f.t)) continue;  // cannot be ordered or asked for; the codec refuses it
      WriterTag& w = wtags_[f.tag];
      if (f.t <= LastT1(w, f.tag)) {
        late[f.tag].push_back(&f);
        spans[f.tag].Add(f.t);
        continue;
      }
      if (w.seal >= 0 && f.t <= seals[static_cast<std::size_t>(w.seal)].tail->back_t()) {
        seals[static_cast<std::size_t>(w.seal)].extra.push_back(&f);
        continue;
      }
      const std::size_t begin = log_buf_.size();
      chunk::AppendRecord(f, &log_buf_);
      fresh.push_back(Fresh{&f, &w, begin, log_buf_.size()});
      if (!w.known) spans[f.tag].Add(f.t);
    }
  }

  Transaction tx(*writer_);
  std::int64_t log_id = 0;
  if (!fresh.empty()) {
    Statement& s = W(kInsertLog);
    ScopedReset reset(s);
    s.BindBlob(1, log_buf_);
    s.Step();
    log_id = writer_->LastInsertRowid();
  }
  const double wall = db::WallClockNow();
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
      s.Bind(10, std::string_view(item.state));
      if (item.level) {
        s.Bind(11, *item.level);
      } else {
        s.BindNull(11);
      }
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
  std::vector<std::pair<const std::string*, double>> sealed_t1;
  for (const Seal& seal : seals) {
    const auto [first, last] = chunks_.Seal(*seal.tag, *seal.tail, seal.extra);
    spans[*seal.tag].Add(first);
    spans[*seal.tag].Add(last);
    sealed_t1.emplace_back(seal.tag, last);
  }
  for (auto& [tag, fixes] : late) chunks_.MergeLate(tag, fixes);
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
  for (const auto& [generation, tag] : open_order_) {
    const auto it = tails.find(tag);
    if (it == tails.end() || it->second.generation != generation) continue;
    if (wtags_[tag].seal >= 0) continue;
    keep = std::min(keep, it->second.first_log);
    break;  // open_order_ is in order of first_log
  }
  if (keep > log_floor_) {
    Statement& s = W(kDeleteLogBelow);
    ScopedReset reset(s);
    s.Bind(1, keep);
    s.Step();
  }
  tx.Commit();

  // 5. Memory follows the commit.
  if (keep > log_floor_) log_floor_ = keep;
  std::lock_guard<std::mutex> tails_lock(tails_->mu);
  // Before the erase below: the keys of `spans` are views of the sealed tails' names.
  for (const auto& [tag, span] : spans) wtags_[std::string(tag)].known = true;
  for (const auto& [tag, t1] : sealed_t1) {
    const std::string id = *tag;  // *tag lives in the map entry erased next
    WriterTag& w = wtags_[id];
    w.last_t1 = t1;  // later than any chunk of the tag before (the invariant)
    w.t1_loaded = true;
    w.tail = nullptr;
    full_.erase(id);
    tails.erase(id);
  }
  for (const Fresh& fr : fresh) {
    AppendToTail(fr.fix->tag, fr.fix->t, fr.w,
                 std::string_view(log_buf_).substr(fr.begin, fr.end - fr.begin), log_id, now);
  }
  while (!open_order_.empty()) {  // drop the names of sealed tails from the front
    const auto it = tails.find(open_order_.front().second);
    if (it != tails.end() && it->second.generation == open_order_.front().first) break;
    open_order_.pop_front();
  }
}

// Adds a fix's record (held in log row `log_id`) to its tag's tail, opening one. Under tails mu.
void WritePath::AppendToTail(const std::string& tag, double t, WriterTag* w,
                             std::string_view record, std::int64_t log_id, Clock::time_point now) {
  if (w->tail == nullptr) w->tail = &tails_->map.try_emplace(tag).first->second;
  Tail& tail = *w->tail;
  if (tail.empty()) {
    tail.first_log = log_id;
    tail.opened = now;
    tail.generation = ++generations_;
    tail.seal_at = SealAt(tag, w);
    open_order_.emplace_back(tail.generation, tag);
  }
  tail.Insert(t, record);
  if (static_cast<int>(tail.size()) >= tail.seal_at) full_.insert(tag);
  w->known = true;
}

void WritePath::ReplayLog() {
  std::lock_guard<std::mutex> write_lock(mu_);
  Statement s(*writer_, kReadLog);
  ScopedReset reset(s);
  const Clock::time_point now = Clock::now();
  core::Fix fix;
  std::lock_guard<std::mutex> lock(tails_->mu);
  while (s.Step()) {
    const std::int64_t id = s.ColumnInt(0);
    if (log_floor_ == 0) log_floor_ = id;
    std::string_view in = s.ColumnBlob(1);
    while (!in.empty()) {
      const std::string_view before = in;
      if (!chunk::ReadRecord(&in, &fix)) {
        throw DbError(11,
                      "database " + path_ + " holds a corrupt track_log row " + std::to_string(id));
      }
      WriterTag& w = wtags_[fix.tag];
      if (fix.t <= LastT1(w, fix.tag)) {
        w.known = true;
        continue;
      }
      AppendToTail(fix.tag, fix.t, &w, before.substr(0, before.size() - in.size()), id, now);
    }
  }
}

std::int64_t WritePath::DeleteOlderThan(double cutoff, std::int64_t max_rows) {
  if (max_rows <= 0) return 0;
  // Tails holding old fixes (late data, a replay) are sealed first, so retention sees only chunks.
  Write(nullptr, 0, false, cutoff);
  std::lock_guard<std::mutex> lock(mu_);
  Transaction tx(*writer_);
  std::vector<std::string> tags;
  {
    Statement& s = W(kTagIds);
    ScopedReset reset(s);
    while (s.Step()) tags.emplace_back(s.ColumnText(0));
  }
  // Per tag, its oldest chunks: whole ones deleted, the one across the cutoff (or the one the row
  // budget ends in) rewritten without its old fixes.
  std::int64_t deleted = chunks_.DeleteOlderThan(tags, cutoff, max_rows);
  if (deleted < max_rows) {
    Statement& s = W(kDeleteOldRaw);
    ScopedReset reset(s);
    s.Bind(1, cutoff);
    s.Bind(2, max_rows - deleted);
    s.Step();
    deleted += writer_->Changes();
  }
  tx.Commit();
  for (auto& [tag, w] : wtags_) w.t1_loaded = false;  // a tag may have lost its last chunk
  return deleted;
}

}  // namespace rtls::db::sqlite_store
