#include "db/export.h"

#include <algorithm>
#include <charconv>
#include <cmath>

#include "core/fix_json.h"

namespace rtls::db {
namespace {

// A CSV field: as is unless it holds a separator, a quote or a line break (IDs never do, by the
// contract's character set, but a zone name might one day).
void AppendCsvText(std::string_view s, std::string* out) {
  if (s.find_first_of(",\"\r\n") == std::string_view::npos) {
    out->append(s);
    return;
  }
  out->push_back('"');
  for (char c : s) {
    if (c == '"') out->push_back('"');
    out->push_back(c);
  }
  out->push_back('"');
}

// Shortest round-trip text; an empty field for a non-finite number.
void AppendCsvNumber(double v, std::string* out) {
  if (!std::isfinite(v)) return;
  core::AppendJsonNumber(v, out);  // the same text as the JSON formats
}

void AppendInt(int v, std::string* out) {
  char buf[16];
  const auto res = std::to_chars(buf, buf + sizeof buf, v);
  out->append(buf, res.ptr);
}

// Collects output and hands it on in chunks of about `chunk_bytes`.
class ChunkBuffer {
 public:
  ChunkBuffer(const ChunkWriter& write, std::size_t chunk_bytes, ExportResult* result)
      : write_(write), chunk_bytes_(std::max<std::size_t>(chunk_bytes, 1024)), result_(result) {
    buf_.reserve(chunk_bytes_ + 4096);
  }
  std::string* buf() { return &buf_; }
  // Passes the buffer on once it is full; false when the writer aborted.
  bool MaybeFlush() { return buf_.size() < chunk_bytes_ || Flush(); }
  bool Flush() {
    if (result_->aborted) return false;
    if (buf_.empty()) return true;
    result_->bytes += static_cast<std::int64_t>(buf_.size());
    if (!write_(std::string_view(buf_))) result_->aborted = true;
    buf_.clear();
    return !result_->aborted;
  }

 private:
  const ChunkWriter& write_;
  std::size_t chunk_bytes_;
  ExportResult* result_;
  std::string buf_;
};

class Formatter {
 public:
  Formatter(ExportFormat format, ChunkBuffer* out) : format_(format), out_(out) {}
  void Begin() {
    if (format_ == ExportFormat::kCsv) AppendCsvHeader(out_->buf());
    if (format_ == ExportFormat::kGeoJson) AppendGeoJsonPrologue(out_->buf());
  }
  bool Row(const core::Fix& fix) {
    std::string* buf = out_->buf();
    switch (format_) {
      case ExportFormat::kCsv:
        AppendCsvRow(fix, buf);
        break;
      case ExportFormat::kGeoJson:
        AppendGeoJsonFeature(fix, first_, buf);
        break;
      case ExportFormat::kNdjson:
        core::AppendFixJson(fix, buf);
        buf->push_back('\n');
        break;
    }
    first_ = false;
    return out_->MaybeFlush();
  }
  void End() {
    if (format_ == ExportFormat::kGeoJson) AppendGeoJsonEpilogue(out_->buf());
  }

 private:
  ExportFormat format_;
  ChunkBuffer* out_;
  bool first_ = true;
};

}  // namespace

std::optional<ExportFormat> ParseExportFormat(std::string_view name) {
  if (name == "csv") return ExportFormat::kCsv;
  if (name == "geojson") return ExportFormat::kGeoJson;
  if (name == "ndjson") return ExportFormat::kNdjson;
  return std::nullopt;
}

const char* ExportFormatName(ExportFormat format) {
  switch (format) {
    case ExportFormat::kCsv:
      return "csv";
    case ExportFormat::kGeoJson:
      return "geojson";
    case ExportFormat::kNdjson:
      return "ndjson";
  }
  return "ndjson";
}

const char* ExportContentType(ExportFormat format) {
  switch (format) {
    case ExportFormat::kCsv:
      return "text/csv";
    case ExportFormat::kGeoJson:
      return "application/geo+json";
    case ExportFormat::kNdjson:
      return "application/x-ndjson";
  }
  return "application/x-ndjson";
}

void AppendCsvHeader(std::string* out) {
  out->append("tag,t,x,y,z,cov_xx,cov_xy,cov_yy,zone,anchors,residual,source,filtered\n");
}

void AppendCsvRow(const core::Fix& fix, std::string* out) {
  AppendCsvText(fix.tag, out);
  out->push_back(',');
  AppendCsvNumber(fix.t, out);
  out->push_back(',');
  AppendCsvNumber(fix.pos.x(), out);
  out->push_back(',');
  AppendCsvNumber(fix.pos.y(), out);
  out->push_back(',');
  AppendCsvNumber(fix.pos.z(), out);
  out->push_back(',');
  AppendCsvNumber(fix.cov(0, 0), out);
  out->push_back(',');
  AppendCsvNumber(fix.cov(0, 1), out);
  out->push_back(',');
  AppendCsvNumber(fix.cov(1, 1), out);
  out->push_back(',');
  AppendCsvText(fix.zone, out);
  out->push_back(',');
  AppendInt(fix.anchors, out);
  out->push_back(',');
  AppendCsvNumber(fix.residual, out);
  out->push_back(',');
  out->append(core::FixSourceName(fix.source));
  out->append(fix.filtered ? ",true\n" : ",false\n");
}

void AppendGeoJsonPrologue(std::string* out) {
  // RFC 7946 knows only WGS84; these coordinates are not, so a foreign member says what they are.
  out->append(
      "{\"type\":\"FeatureCollection\","
      "\"frame\":{\"type\":\"local\",\"units\":\"m\",\"note\":\"site-local Cartesian frame in "
      "metres (not WGS84): coordinates are [x, y, z] of the site file\"},"
      "\"features\":[\n");
}

void AppendGeoJsonFeature(const core::Fix& fix, bool first, std::string* out) {
  if (!first) out->append(",\n");
  out->append("{\"type\":\"Feature\",\"geometry\":{\"type\":\"Point\",\"coordinates\":[");
  core::AppendJsonNumber(fix.pos.x(), out);
  out->push_back(',');
  core::AppendJsonNumber(fix.pos.y(), out);
  out->push_back(',');
  core::AppendJsonNumber(fix.pos.z(), out);
  out->append("]},\"properties\":{\"tag\":");
  core::AppendJsonString(fix.tag, out);
  out->append(",\"t\":");
  core::AppendJsonNumber(fix.t, out);
  out->append(",\"cov\":[");
  core::AppendJsonNumber(fix.cov(0, 0), out);
  out->push_back(',');
  core::AppendJsonNumber(fix.cov(0, 1), out);
  out->push_back(',');
  core::AppendJsonNumber(fix.cov(1, 1), out);
  out->append("],\"zone\":");
  if (fix.zone.empty()) {
    out->append("null");
  } else {
    core::AppendJsonString(fix.zone, out);
  }
  out->append(",\"anchors\":");
  AppendInt(fix.anchors, out);
  out->append(",\"rejected\":[");
  for (std::size_t i = 0; i < fix.rejected.size(); ++i) {
    if (i > 0) out->push_back(',');
    core::AppendJsonString(fix.rejected[i], out);
  }
  out->append("],\"residual\":");
  core::AppendJsonNumber(fix.residual, out);
  out->append(",\"source\":\"");
  out->append(core::FixSourceName(fix.source));
  out->append(fix.filtered ? "\",\"filtered\":true" : "\",\"filtered\":false");
  core::AppendFixItemJson(fix, out);
  out->append("}}");
}

void AppendGeoJsonEpilogue(std::string* out) { out->append("\n]}\n"); }

ExportResult ExportTracks(TrackStore& store, const ExportRequest& request,
                          const ChunkWriter& write) {
  ExportResult result;
  ChunkBuffer buffer(write, request.chunk_bytes, &result);
  Formatter formatter(request.format, &buffer);
  formatter.Begin();
  if (!request.transform && request.format == ExportFormat::kNdjson) {
    // NDJSON is the stored text of each fix, a line each: a copy, no number formatting.
    store.ScanTrackJson(request.tags, request.from, request.to, [&](std::string_view json) {
      ++result.rows;
      std::string* buf = buffer.buf();
      buf->append(json);
      buf->push_back('\n');
      return buffer.MaybeFlush();
    });
  } else if (!request.transform) {
    store.ScanTracks(request.tags, request.from, request.to, [&](const core::Fix& fix) {
      ++result.rows;
      return formatter.Row(fix);
    });
  } else {
    // One tag's sequence at a time through the transform (e.g. a smoother needs all of it).
    std::vector<std::string> tags = request.tags;
    if (tags.empty()) {
      for (const TagRecord& tag : store.Tags()) tags.push_back(tag.id);
    }
    std::sort(tags.begin(), tags.end());
    tags.erase(std::unique(tags.begin(), tags.end()), tags.end());
    std::vector<core::Fix> track;
    for (const std::string& tag : tags) {
      track.clear();
      store.ScanTracks({tag}, request.from, request.to, [&](const core::Fix& fix) {
        track.push_back(fix);
        return true;
      });
      request.transform(&track);
      for (const core::Fix& fix : track) {
        ++result.rows;
        if (!formatter.Row(fix)) break;
      }
      if (result.aborted) break;
    }
  }
  if (!result.aborted) {
    formatter.End();
    buffer.Flush();
  }
  return result;
}

}  // namespace rtls::db
