// The byte formats of the track store (internal to db/, schema v4):
//
// - A chunk: one tag's consecutive fixes, ordered by t without repeats, as the contract's Fix JSON
//   texts (core's AppendFixJson, byte for byte) behind an index of (t, end offset). A track answer
//   or an NDJSON export copies the texts; nothing formats a number at read time.
//     u8 format | u32 n | n x (f64 t, u32 end) | texts                       format 1, plain
//     u8 format | u32 n | n x (f64 t, u32 end) | u32 size | LZ4 block of texts  format 2
//   `end` is the end of fix i's text, counted from the start of the texts (`size` bytes in all).
//   The texts are LZ4-compressed (2.2x on 32 fixes) unless that does not make them smaller.
// - A fix record: one Fix in binary, what the write-ahead log and the in-memory tails hold until a
//   chunk is sealed (a third of the JSON's size; exact: the text made from it at sealing is the
//   same the live feed sent).
//     u16 tag length | tag | f64 t, x, y, z, cov xx, xy, yy | u8 zone length | zone | i32 anchors |
//     u8 rejected count | (u8 length | id) ... | f64 residual | u8 source | u8 flags [| f64 cov zz]
//     [| u8 item state | i16 item level]
//   flags bit 0: filtered; bit 1: the fix was solved in 3D and its z variance follows (v1.1
//   sigma_z); records written before v1.1 have flags 0 or 1 and read as before. Bit 2: an item's
//   fix, its state (1 settling, 2 at_rest, 3 moving) and level (-1: none) follow.
// Integers and doubles are little-endian (the file is not portable to a big-endian machine; the
// format byte would say so if it ever had to be).
// Every decoder checks every length against the bytes it has and returns false (never reads past
// the end) on a short or malformed input: a corrupt file is an error, not a crash.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/fix.h"

namespace rtls::db::chunk {

inline constexpr std::uint8_t kFormatPlain = 1;
inline constexpr std::uint8_t kFormatLz4 = 2;

// Builds a chunk from texts added in order of t (strictly increasing; the caller sorts).
class Builder {
 public:
  void Clear();
  void Add(double t, std::string_view json);
  std::size_t size() const { return ts_.size(); }
  double first_t() const { return ts_.front(); }
  double last_t() const { return ts_.back(); }
  // The chunk's bytes (valid until the next call on the builder); `compress` false: format 1.
  std::string_view Finish(bool compress = true);

 private:
  std::vector<double> ts_;
  std::vector<std::uint32_t> ends_;
  std::string texts_;
  std::string out_;
};

// A parsed chunk, over bytes that must outlive it (or, compressed, over its own copy of the texts:
// keep one View for many chunks, it reuses that buffer).
class View {
 public:
  View() = default;
  View(const View&) = delete;
  View& operator=(const View&) = delete;
  // False when `bytes` is not a well-formed chunk (wrong format byte, short, ends out of order,
  // times not increasing, texts that do not decompress to their stated size).
  bool Parse(std::string_view bytes);
  std::size_t size() const { return n_; }
  double t(std::size_t i) const;
  std::string_view text(std::size_t i) const;
  // The first index whose t >= `t` (size() when none).
  std::size_t LowerBound(double t) const;

 private:
  std::string inflated_;
  const char* index_ = nullptr;
  const char* texts_ = nullptr;
  std::size_t texts_size_ = 0;
  std::size_t n_ = 0;
};

// Appends `fix` as a record. Throws DbError when a name does not fit its length field (the codec's
// limits are far below).
void AppendRecord(const core::Fix& fix, std::string* out);
// Reads one record from the front of `*in` into `*fix` (its strings reused) and advances `*in`;
// false on a short or malformed record.
bool ReadRecord(std::string_view* in, core::Fix* fix);

// Parses a text AppendFixJson wrote back into a Fix: tag, t, pos, cov xx/xy/yy and zz from the
// optional sigma_z (the rest of the covariance is 0: the contract and the store keep the
// horizontal part and the height's sigma), zone, anchors, rejected,
// residual, source, filtered, and an item's state and level. `null` numbers read as NaN. False on
// anything else (it is the reader of the store's own text, strict on purpose; not a general JSON
// parser).
bool ParseFixJson(std::string_view json, core::Fix* fix);

}  // namespace rtls::db::chunk
