#include "server/json_writer.h"

#include <charconv>

#include "core/fix_json.h"

namespace rtls::server {

void JsonWriter::BeforeValue() {
  if (after_key_) {
    after_key_ = false;
    return;
  }
  if (depth_ == 0) return;
  assert(!in_object_[depth_ - 1]);  // an object member needs its Key() first
  if (has_member_[depth_ - 1]) out_->push_back(',');
  has_member_[depth_ - 1] = true;
}

JsonWriter& JsonWriter::Open(char c) {
  BeforeValue();
  assert(depth_ < kMaxDepth);
  out_->push_back(c);
  has_member_[depth_] = false;
  in_object_[depth_] = c == '{';
  ++depth_;
  return *this;
}

JsonWriter& JsonWriter::Close(char c) {
  assert(depth_ > 0 && !after_key_ && in_object_[depth_ - 1] == (c == '}'));
  --depth_;
  out_->push_back(c);
  return *this;
}

JsonWriter& JsonWriter::Key(std::string_view key) {
  assert(depth_ > 0 && in_object_[depth_ - 1] && !after_key_);
  if (has_member_[depth_ - 1]) out_->push_back(',');
  has_member_[depth_ - 1] = true;
  core::AppendJsonString(key, out_);
  out_->push_back(':');
  after_key_ = true;
  return *this;
}

JsonWriter& JsonWriter::String(std::string_view s) {
  BeforeValue();
  core::AppendJsonString(s, out_);
  return *this;
}

JsonWriter& JsonWriter::Number(double v) {
  BeforeValue();
  core::AppendJsonNumber(v, out_);
  return *this;
}

JsonWriter& JsonWriter::Int(std::int64_t v) {
  BeforeValue();
  char buf[24];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  out_->append(buf, res.ptr);
  return *this;
}

JsonWriter& JsonWriter::Bool(bool v) {
  BeforeValue();
  out_->append(v ? "true" : "false");
  return *this;
}

JsonWriter& JsonWriter::Null() {
  BeforeValue();
  out_->append("null");
  return *this;
}

JsonWriter& JsonWriter::Fix(const core::Fix& fix) {
  BeforeValue();
  core::AppendFixJson(fix, out_);
  return *this;
}

JsonWriter& JsonWriter::Raw(std::string_view json) {
  BeforeValue();
  out_->append(json);
  return *this;
}

}  // namespace rtls::server
