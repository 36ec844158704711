#include "db/pg_chunk.h"

#include <charconv>
#include <system_error>

namespace rtls::db::pg {
namespace {

// "{a,b,c}" -> each element (numbers only: no quotes, no NULL); false on anything else.
template <typename Element>
bool ParseArray(std::string_view s, const Element& element) {
  if (s.size() < 2 || s.front() != '{' || s.back() != '}') return false;
  s = s.substr(1, s.size() - 2);
  while (!s.empty()) {
    const std::size_t comma = s.find(',');
    if (!element(s.substr(0, comma))) return false;
    if (comma == std::string_view::npos) break;
    s.remove_prefix(comma + 1);
    if (s.empty()) return false;  // a trailing comma
  }
  return true;
}

template <typename T>
bool ParseNumber(std::string_view v, std::vector<T>* out) {
  T x{};
  const auto [p, ec] = std::from_chars(v.data(), v.data() + v.size(), x);
  if (ec != std::errc() || p != v.data() + v.size()) return false;
  out->push_back(x);
  return true;
}

}  // namespace

bool StoredChunk::Parse(std::string_view ts, std::string_view ends, std::string_view json) {
  json_ = json;
  ts_.clear();
  ends_.clear();
  if (!ParseArray(ts, [this](std::string_view v) { return ParseNumber(v, &ts_); }) ||
      !ParseArray(ends, [this](std::string_view v) { return ParseNumber(v, &ends_); })) {
    return false;
  }
  if (ts_.empty() || ts_.size() != ends_.size() || ends_.back() != json_.size()) return false;
  for (std::size_t i = 0; i < ts_.size(); ++i) {
    if (i > 0 && !(ts_[i] > ts_[i - 1])) return false;  // also refuses NaN
    const std::size_t begin = i == 0 ? 0 : ends_[i - 1] + std::size_t{1};
    if (i > 0 && (ends_[i - 1] >= json_.size() || json_[ends_[i - 1]] != ',')) return false;
    if (ends_[i] <= begin || ends_[i] > json_.size()) return false;
  }
  return true;
}

std::string_view StoredChunk::text(std::size_t i) const {
  const std::size_t begin = i == 0 ? 0 : ends_[i - 1] + std::size_t{1};
  return json_.substr(begin, ends_[i] - begin);
}

}  // namespace rtls::db::pg
