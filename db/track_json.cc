#include "db/track_json.h"

#include "core/fix_json.h"

namespace rtls::db {

TrackJsonPage TrackStore::AppendTrackPoints(const std::string& tag, double from, double to,
                                            int limit, std::string* out) {
  const TrackPage page = Track(tag, from, to, limit);
  out->reserve(out->size() + page.points.size() * 240);
  for (std::size_t i = 0; i < page.points.size(); ++i) {
    if (i > 0) out->push_back(',');
    core::AppendFixJson(page.points[i], out);
  }
  return TrackJsonPage{page.points.size(), page.next};
}

std::int64_t TrackStore::ScanTrackJson(const std::vector<std::string>& tags, double from, double to,
                                       const FixJsonVisitor& visit) {
  std::string json;
  return ScanTracks(tags, from, to, [&](const core::Fix& fix) {
    json.clear();
    core::AppendFixJson(fix, &json);
    return visit(json);
  });
}

}  // namespace rtls::db
