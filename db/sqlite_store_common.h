// What the parts of SqliteTrackStore share (internal to db/): the clock, the error of a corrupt
// row, and a fix as a chunk needs it.
#pragma once

#include <chrono>
#include <limits>
#include <string>
#include <string_view>
#include <vector>

#include "core/fix.h"
#include "db/error.h"

namespace rtls::db::sqlite_store {

using Clock = std::chrono::steady_clock;

inline constexpr double kInf = std::numeric_limits<double>::infinity();

inline DbError Corrupt(const std::string& what, const std::string& tag) {
  return DbError(11, "database holds a corrupt " + what + " of tag '" + tag + "'");
}

// A fix as one chunk needs it: its time and its JSON text.
struct TimedText {
  double t;
  std::string json;
};

// Sorts by t and keeps the last of equal times (stable: a later entry replaces an earlier one).
void SortUnique(std::vector<TimedText>* v);
// Appends the (t, text) pairs of a chunk's bytes; throws Corrupt when they do not parse.
void AppendChunkTexts(std::string_view bytes, const std::string& tag, std::vector<TimedText>* out);
// Appends the JSON text of a fix record (db/track_chunk.h) of `tag`; `scratch` is reused.
void AppendRecordJson(const std::string& tag, std::string_view record, core::Fix* scratch,
                      std::string* out);

}  // namespace rtls::db::sqlite_store
