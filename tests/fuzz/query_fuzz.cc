// Fuzz target: the query parameters of track, export and the accuracy grid (server/query_params.h).
// A raw query string is split and decoded as httplib does, then parsed: every answer is either a
// valid query (finite times in order, a limit in range, valid tag ids) or an error naming a
// parameter, with its JSON well formed; nothing crashes.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <string_view>

#include "core/site.h"
#include "server/query_params.h"

namespace {

void CheckError(const rtls::server::QueryError& e) {
  if (e.message.rfind(e.param + ": ", 0) != 0) std::abort();
  const nlohmann::json j = nlohmann::json::parse(e.Json(), nullptr, false);
  if (!j.is_object() || j.value("code", "") != "bad_parameter" || j.value("param", "") != e.param) {
    std::abort();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view raw(reinterpret_cast<const char*>(data), size);
  const rtls::server::QueryParams params = rtls::server::SplitQueryString(raw);

  rtls::server::TrackQuery track;
  rtls::server::QueryError error;
  if (rtls::server::ParseTrackQuery(params, &track, &error)) {
    if (!std::isfinite(track.from) || !std::isfinite(track.to) || track.from > track.to)
      std::abort();
    if (track.limit < 1 || track.limit > rtls::server::kMaxTrackLimit) std::abort();
  } else {
    CheckError(error);
  }

  rtls::server::ExportQuery query;
  if (rtls::server::ParseExportQuery(params, &query, &error)) {
    if (!std::isfinite(query.from) || !std::isfinite(query.to) || query.from > query.to)
      std::abort();
    if (query.tags.size() > rtls::server::kMaxExportTags) std::abort();
    for (const std::string& tag : query.tags) {
      if (!rtls::core::IsValidId(tag)) std::abort();
    }
  } else {
    CheckError(error);
  }

  rtls::server::AccuracyGridQuery grid;
  if (rtls::server::ParseAccuracyGridQuery(params, &grid, &error)) {
    if (!(grid.step >= rtls::server::kMinGridStep && grid.step <= rtls::server::kMaxGridStep))
      std::abort();
    if (!grid.zone.empty() && !rtls::core::IsValidId(grid.zone)) std::abort();
  } else {
    CheckError(error);
  }
  return 0;
}
