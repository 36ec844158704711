// Streams stored tracks out as CSV, GeoJSON or NDJSON (CONTRACT.md section 3, export), in chunks,
// without loading the tracks whole: rows go from a cursor over the store to a buffer that is
// handed to the caller's writer each time it reaches `chunk_bytes`.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/fix.h"
#include "db/track_store.h"

namespace rtls::db {

enum class ExportFormat { kCsv, kGeoJson, kNdjson };

// "csv", "geojson", "ndjson" (the contract's `format` words); nullopt for anything else.
std::optional<ExportFormat> ParseExportFormat(std::string_view name);
const char* ExportFormatName(ExportFormat format);
// "text/csv", "application/geo+json", "application/x-ndjson".
const char* ExportContentType(ExportFormat format);

// Receives the output in order; return false to abort (e.g. the client went away).
using ChunkWriter = std::function<bool(std::string_view chunk)>;
// Optional per-tag transform (e.g. core's RTS smoother for a "smoothed" export): called with one
// tag's whole sequence in [from, to], ordered by t, before it is written; it may change, drop or
// add fixes. With a transform one tag's track is held in memory at a time.
using TrackTransform = std::function<void(std::vector<core::Fix>* track)>;

struct ExportRequest {
  std::vector<std::string> tags;  // empty: every tag
  double from = -1e300;           // s, inclusive
  double to = 1e300;              // s, inclusive
  ExportFormat format = ExportFormat::kNdjson;
  std::size_t chunk_bytes = 64 * 1024;
  TrackTransform transform;  // empty: the stored fixes as they are
};

struct ExportResult {
  std::int64_t rows = 0;  // fixes written
  std::int64_t bytes = 0;
  bool aborted = false;  // the writer returned false
};

// Streams the request's fixes, ordered by tag then t. Throws DbError when the store fails
// (already written chunks stay written; the caller ends the response). Thread safe as the
// store's reads are.
ExportResult ExportTracks(TrackStore& store, const ExportRequest& request,
                          const ChunkWriter& write);

// The formatters, for callers that produce fixes from elsewhere. Each appends to `out`.
// CSV header: "tag,t,x,y,z,cov_xx,cov_xy,cov_yy,zone,anchors,residual,source,filtered\n".
void AppendCsvHeader(std::string* out);
void AppendCsvRow(const core::Fix& fix, std::string* out);
// GeoJSON: prologue, then features separated by ",\n" (`first` false after the first), epilogue.
void AppendGeoJsonPrologue(std::string* out);
void AppendGeoJsonFeature(const core::Fix& fix, bool first, std::string* out);
void AppendGeoJsonEpilogue(std::string* out);

}  // namespace rtls::db
