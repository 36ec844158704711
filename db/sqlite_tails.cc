#include "db/sqlite_tails.h"

#include <algorithm>

#include "core/fix_json.h"
#include "db/track_chunk.h"

namespace rtls::db::sqlite_store {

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

void AppendRecordJson(const std::string& tag, std::string_view record, core::Fix* scratch,
                      std::string* out) {
  std::string_view in(record);
  if (!chunk::ReadRecord(&in, scratch)) throw Corrupt("log record", tag);
  core::AppendFixJson(*scratch, out);
}

void Tail::Insert(double t, std::string_view record) {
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

std::vector<TailEntry> Tails::Copy(const std::string& tag, double from, double to,
                                   double* tail_first) const {
  std::vector<TailEntry> out;
  std::lock_guard<std::mutex> lock(mu);
  *tail_first = kInf;
  const auto it = map.find(tag);
  if (it == map.end() || it->second.empty()) return out;
  const Tail& tail = it->second;
  *tail_first = tail.front_t();
  for (std::size_t i = 0; i < tail.size(); ++i) {
    if (tail.t(i) >= from && tail.t(i) <= to) {
      out.push_back(TailEntry{tail.t(i), std::string(tail.record(i))});
    }
  }
  return out;
}

void Tails::Overlay(TagRecord* tag) const {
  std::lock_guard<std::mutex> lock(mu);
  OverlayLocked(tag);
}

void Tails::OverlayLocked(TagRecord* tag) const {
  const auto it = map.find(tag->id);
  if (it == map.end() || it->second.empty()) return;
  const double first = it->second.front_t();
  const double last = it->second.back_t();
  if (tag->first_seen == 0.0 || first < tag->first_seen) tag->first_seen = first;
  tag->last_seen = std::max(tag->last_seen, last);
}

bool Tails::Latest(const std::string& tag, core::Fix* fix) const {
  std::lock_guard<std::mutex> lock(mu);
  const auto it = map.find(tag);
  if (it == map.end() || it->second.empty()) return false;
  std::string_view in(it->second.record(it->second.size() - 1));
  if (!chunk::ReadRecord(&in, fix)) throw Corrupt("log record", tag);
  return true;
}

std::int64_t Tails::Count() const {
  std::lock_guard<std::mutex> lock(mu);
  std::int64_t n = 0;
  for (const auto& [tag, tail] : map) n += static_cast<std::int64_t>(tail.size());
  return n;
}

}  // namespace rtls::db::sqlite_store
