// Sealing, for SqliteTrackStore (internal to db/): the track_chunks table from the writer's side.
// A tail becomes one chunk row (Seal); fixes at or before a tag's last chunk end are merged into
// the chunk holding their time (MergeLate); retention deletes or trims a tag's oldest chunks.
// Per tag, chunks stay disjoint in time and ordered. Used under the write path's mutex, inside
// its transaction.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <unordered_map>
#include <utility>
#include <vector>

#include "core/fix.h"
#include "db/sqlite.h"
#include "db/sqlite_store_common.h"
#include "db/sqlite_tails.h"
#include "db/track_chunk.h"

namespace rtls::db::sqlite_store {

class Chunks {
 public:
  // `writer` (the write connection) must outlive this; `chunk_fixes` as SqliteOptions'.
  Chunks(sqlite::Connection* writer, int chunk_fixes);

  // t1 of the tag's last chunk, -infinity when it has none (a query).
  double LastT1(const std::string& tag);
  // Inserts `tail`'s fixes, with `extra` (this Write's fixes inside the tail's time range; a later
  // fix of an equal time wins), as one chunk; returns its first and last t.
  std::pair<double, double> Seal(const std::string& tag, const Tail& tail,
                                 const std::vector<const core::Fix*>& extra);
  // Merges fixes at or before the tag's last chunk end into the chunks (each goes into the chunk
  // that holds or precedes its time, or the first chunk). Sorts `late`.
  void MergeLate(const std::string& tag, std::vector<const core::Fix*>& late);
  // Per tag, deletes whole chunks older than `cutoff` and rewrites the one across it (or the one
  // the row budget ends in) without its old fixes, up to `max_rows` fixes; returns how many.
  std::int64_t DeleteOlderThan(const std::vector<std::string>& tags, double cutoff,
                               std::int64_t max_rows);

 private:
  sqlite::Statement& W(const char* sql) { return *statements_.at(sql); }
  void InsertBuilt(const std::string& tag);
  void StepBuilt(sqlite::Statement& s);
  void Build(const std::vector<TimedText>& fixes, std::size_t begin, std::size_t end);
  void Insert(const std::string& tag, const std::vector<TimedText>& fixes, std::size_t begin,
              std::size_t end);
  void Update(std::int64_t id, const std::vector<TimedText>& fixes, std::size_t begin,
              std::size_t end);
  void Rewrite(const std::string& tag, std::int64_t id, const std::vector<TimedText>& fixes);

  const int chunk_fixes_;
  std::unordered_map<const char*, std::unique_ptr<sqlite::Statement>> statements_;
  chunk::Builder builder_;
  std::string json_buf_;  // one fix's text at sealing (its capacity kept)
};

}  // namespace rtls::db::sqlite_store
