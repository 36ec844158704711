// The one small streaming JSON writer under every wire shape (server/wire.h, server/omlox_wire.h).
// It appends to a caller's string, puts the commas itself and knows where it is: a shape is written
// front to back and closed by the function that opened it, never handed on open or reopened.
//
//   JsonWriter w(&out);
//   w.BeginObject().Key("id").String(z.id).Key("n").Int(3).EndObject();
//
// Numbers are core's (core/fix_json.h): the shortest text that reads back to the same double, null
// for a non-finite one; Int() writes an integer as an integer (5000, never 5000.0). Fix() writes
// core's one Fix encoding (also the store's format); Raw() splices already-encoded JSON (the
// stored Fix texts of a track page) without re-encoding it.
#pragma once

#include <cassert>
#include <cstdint>
#include <string>
#include <string_view>

#include "core/fix.h"

namespace rtls::server {

class JsonWriter {
 public:
  explicit JsonWriter(std::string* out) : out_(out) {}

  JsonWriter& BeginObject() { return Open('{'); }
  JsonWriter& EndObject() { return Close('}'); }
  JsonWriter& BeginArray() { return Open('['); }
  JsonWriter& EndArray() { return Close(']'); }

  // An object member's name; the next value written is its value.
  JsonWriter& Key(std::string_view key);

  JsonWriter& String(std::string_view s);
  JsonWriter& StringOrNull(std::string_view s) {
    return s.empty() ? Null() : String(s);
  }  // "": null
  JsonWriter& Number(double v);
  JsonWriter& Int(std::int64_t v);
  JsonWriter& Bool(bool v);
  JsonWriter& Null();
  JsonWriter& Fix(const core::Fix& fix);
  // One complete JSON value, already encoded.
  JsonWriter& Raw(std::string_view json);
  // Already-encoded array elements: `append(out)` appends zero or more values separated by commas
  // (no leading comma) and returns how many; the writer keeps its commas right after.
  template <typename Append>
  JsonWriter& RawElements(Append&& append) {
    assert(depth_ > 0 && !in_object_[depth_ - 1]);
    const std::size_t mark = out_->size();
    if (has_member_[depth_ - 1]) out_->push_back(',');
    const std::size_t n = static_cast<std::size_t>(append(out_));
    if (n == 0) {
      out_->resize(mark);
    } else {
      has_member_[depth_ - 1] = true;
    }
    return *this;
  }

  // Nesting left open (0 when every object and array is closed).
  int depth() const { return depth_; }

 private:
  static constexpr int kMaxDepth = 32;
  void BeforeValue();
  JsonWriter& Open(char c);
  JsonWriter& Close(char c);

  std::string* out_;
  int depth_ = 0;
  bool after_key_ = false;
  bool has_member_[kMaxDepth] = {};
  bool in_object_[kMaxDepth] = {};
};

}  // namespace rtls::server
