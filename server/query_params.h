// Query parameters of the reading endpoints (CONTRACT.md section 3), checked in one place. Pure:
// no httplib, no I/O, so unit tests and the fuzzer (tests/fuzz/query_fuzz.cc) drive it directly.
// Every violation names its parameter, for a 400 {"error","code":"bad_parameter","param"} answer.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "db/export.h"

namespace rtls::server {

// A query as (name, value) pairs in their order, already percent-decoded (httplib's req.params).
using QueryParams = std::vector<std::pair<std::string, std::string>>;

inline constexpr int kMaxTrackLimit = 100000;
inline constexpr int kDefaultTrackLimit = 1000;
inline constexpr std::size_t kMaxExportTags = 256;

struct QueryError {
  std::string param;    // the parameter at fault
  std::string message;  // "limit: expected an integer in 1..100000"
  // {"error": message, "code": "bad_parameter", "param": param}
  std::string Json() const;
};

// GET /api/v1/tags/{id}/track?from=T&to=T&limit=N
struct TrackQuery {
  double from = -1e300;
  double to = 1e300;
  int limit = kDefaultTrackLimit;
};

// GET /api/v1/export?tags=a,b&from=T&to=T&format=csv|geojson|ndjson&smoothed=0|1
struct ExportQuery {
  double from = -1e300;
  double to = 1e300;
  db::ExportFormat format = db::ExportFormat::kNdjson;
  std::vector<std::string> tags;  // empty: every tag
  bool smoothed = false;
};

// GET /api/v1/accuracy/grid?step=M&zone=ID
inline constexpr double kMinGridStep = 0.25;  // m
inline constexpr double kMaxGridStep = 10.0;  // m
struct AccuracyGridQuery {
  std::string zone;   // a zone id (core::IsValidId); "": the site's bounds
  double step = 0.5;  // m; absent: 0.5 over the site, the engine's 1 m over a zone
};

// False with `error` filled at the first violation; on success every field is set (defaults for
// absent parameters). A parameter given twice, or one the endpoint does not know, is a violation;
// names starting with "_" are ignored (cache busters).
bool ParseTrackQuery(const QueryParams& params, TrackQuery* out, QueryError* error);
bool ParseExportQuery(const QueryParams& params, ExportQuery* out, QueryError* error);
bool ParseAccuracyGridQuery(const QueryParams& params, AccuracyGridQuery* out, QueryError* error);

// Building blocks. A finite decimal number ("12", "-3.5", "1.7e+9"; no spaces, no "+", no inf/nan).
bool ParseFiniteNumber(std::string_view text, double* out);
// A decimal integer of digits only within [min, max].
bool ParseBoundedInt(std::string_view text, long min, long max, long* out);
// Comma-separated tag ids (core::IsValidId each), 1..max_count of them, none empty. `why` names
// the first bad one.
bool ParseTagList(std::string_view text, std::size_t max_count, std::vector<std::string>* out,
                  std::string* why);

// Splits a raw query string ("a=1&b=x%2Cy") into decoded pairs as httplib does ("+" is a space).
QueryParams SplitQueryString(std::string_view query);

}  // namespace rtls::server
