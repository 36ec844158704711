#include "db/sqlite_chunks.h"

#include <algorithm>

#include "core/fix_json.h"

namespace rtls::db::sqlite_store {
namespace {

using sqlite::ScopedReset;
using sqlite::Statement;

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

}  // namespace

Chunks::Chunks(sqlite::Connection* writer, int chunk_fixes) : chunk_fixes_(chunk_fixes) {
  for (const char* sql : {kInsertChunk, kUpdateChunk, kDeleteChunk, kChunkAtOrBefore, kFirstChunk,
                          kLastChunk, kNextChunkT0, kOldestChunkBefore}) {
    statements_.emplace(sql, std::make_unique<Statement>(*writer, sql));
  }
}

double Chunks::LastT1(const std::string& tag) {
  Statement& s = W(kLastChunk);
  ScopedReset reset(s);
  s.Bind(1, std::string_view(tag));
  return s.Step() ? s.ColumnDouble(2) : -kInf;
}

// Inserts what `builder_` holds as a chunk of `tag`.
void Chunks::InsertBuilt(const std::string& tag) {
  Statement& s = W(kInsertChunk);
  ScopedReset reset(s);
  s.Bind(1, std::string_view(tag));
  StepBuilt(s);
}

// Binds what `builder_` holds as ?2 t0, ?3 t1, ?4 n, ?5 data (?1 is the caller's) and runs `s`.
void Chunks::StepBuilt(Statement& s) {
  s.Bind(2, builder_.first_t());
  s.Bind(3, builder_.last_t());
  s.Bind(4, static_cast<std::int64_t>(builder_.size()));
  s.BindBlob(5, builder_.Finish());
  s.Step();
}

void Chunks::Build(const std::vector<TimedText>& fixes, std::size_t begin, std::size_t end) {
  builder_.Clear();
  for (std::size_t i = begin; i < end; ++i) builder_.Add(fixes[i].t, fixes[i].json);
}

void Chunks::Insert(const std::string& tag, const std::vector<TimedText>& fixes, std::size_t begin,
                    std::size_t end) {
  Build(fixes, begin, end);
  InsertBuilt(tag);
}

void Chunks::Update(std::int64_t id, const std::vector<TimedText>& fixes, std::size_t begin,
                    std::size_t end) {
  Build(fixes, begin, end);
  Statement& s = W(kUpdateChunk);
  ScopedReset reset(s);
  s.Bind(1, id);
  StepBuilt(s);
}

// Rewrites chunk `id` as `fixes` (sorted, unique), split into pieces of chunk_fixes when it grew
// past four of them (a long replay of late data into one gap).
void Chunks::Rewrite(const std::string& tag, std::int64_t id, const std::vector<TimedText>& fixes) {
  const std::size_t piece = static_cast<std::size_t>(std::max(1, chunk_fixes_));
  if (fixes.size() <= 4 * piece) {
    Update(id, fixes, 0, fixes.size());
    return;
  }
  Update(id, fixes, 0, piece);
  for (std::size_t b = piece; b < fixes.size(); b += piece) {
    Insert(tag, fixes, b, std::min(fixes.size(), b + piece));
  }
}

std::pair<double, double> Chunks::Seal(const std::string& tag, const Tail& tail,
                                       const std::vector<const core::Fix*>& extra) {
  core::Fix scratch;
  if (extra.empty()) {  // the usual case: the tail's records in order, one text buffer
    builder_.Clear();
    for (std::size_t i = 0; i < tail.size(); ++i) {
      json_buf_.clear();
      AppendRecordJson(tag, tail.record(i), &scratch, &json_buf_);
      builder_.Add(tail.t(i), json_buf_);
    }
    const std::pair<double, double> span(builder_.first_t(), builder_.last_t());
    InsertBuilt(tag);
    return span;
  }
  std::vector<TimedText> texts;
  for (std::size_t i = 0; i < tail.size(); ++i) {
    texts.push_back(TimedText{tail.t(i), std::string()});
    AppendRecordJson(tag, tail.record(i), &scratch, &texts.back().json);
  }
  for (const core::Fix* f : extra) {
    texts.push_back(TimedText{f->t, std::string()});
    core::AppendFixJson(*f, &texts.back().json);
  }
  SortUnique(&texts);
  Insert(tag, texts, 0, texts.size());
  return {texts.front().t, texts.back().t};
}

void Chunks::MergeLate(const std::string& tag, std::vector<const core::Fix*>& late) {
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
      Rewrite(tag, id, merged);
    } else {  // retention removed every chunk of the tag
      const std::size_t piece = static_cast<std::size_t>(std::max(1, chunk_fixes_));
      for (std::size_t b = 0; b < merged.size(); b += piece) {
        Insert(tag, merged, b, std::min(merged.size(), b + piece));
      }
    }
  }
}

std::int64_t Chunks::DeleteOlderThan(const std::vector<std::string>& tags, double cutoff,
                                     std::int64_t max_rows) {
  std::int64_t deleted = 0;
  std::vector<TimedText> texts;
  for (const std::string& tag : tags) {
    while (deleted < max_rows) {
      Statement& s = W(kOldestChunkBefore);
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
        Statement& d = W(kDeleteChunk);
        ScopedReset reset_d(d);
        d.Bind(1, id);
        d.Step();
      } else {
        texts.clear();
        for (std::size_t i = old; i < view.size(); ++i) {
          texts.push_back(TimedText{view.t(i), std::string(view.text(i))});
        }
        s.Reset();  // done with its row before the update
        Update(id, texts, 0, texts.size());
      }
      deleted += static_cast<std::int64_t>(old);
      if (old < view.size()) break;  // the rest of this tag is newer, or the budget is spent
    }
    if (deleted >= max_rows) break;
  }
  return deleted;
}

}  // namespace rtls::db::sqlite_store
