// The wire codec (CONTRACT.md sections 2, 3, 5): ingest bodies -> core::Measurement, and the
// answers' JSON. Decoding validates report by report and names the bad field, so one bad report
// never stops the others. Stateless and thread safe: parsing runs on the connection threads.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "core/engine.h"
#include "core/fix.h"
#include "core/measurement.h"
#include "core/site.h"

namespace rtls::server {

// Limits of one ingest body (one HTTP request or one WebSocket frame).
struct IngestLimits {
  std::size_t max_body_bytes = 4u << 20;  // bytes; larger bodies are 413
  std::size_t max_reports = 10000;        // reports per body; more is 413
  std::size_t max_entries = 32;           // ranges / arrivals / pairs in one report
};

struct RejectedReport {
  std::size_t index = 0;  // position of the report in the body (0 for a single object)
  std::string error;      // "[3].ranges[1].d: expected a finite number"
};

enum class DecodeError {
  kNone,
  kNotJson,        // nothing in the body parses as JSON: 400 invalid_json
  kNotReports,     // JSON, but neither an object nor an array of them: 400 invalid_body
  kTooLarge,       // body bytes over the limit: 413 too_large
  kTooManyReports  // more reports than the limit: 413 too_many_reports
};

struct DecodeResult {
  DecodeError error = DecodeError::kNone;
  std::string message;  // why, when error != kNone
  std::vector<core::Measurement> measurements;  // the accepted reports, in body order
  std::vector<std::string> raw;  // each accepted report's JSON text, when DecodeContext::keep_raw
  std::vector<RejectedReport> rejected;
  std::size_t total = 0;  // reports seen (accepted + rejected)
};

// What a report is checked against beyond its own shape. `site` may be null (shape only); with a
// site, anchors must be the site's, and with `strict_tags` tags too.
struct DecodeContext {
  const core::Site* site = nullptr;
  bool strict_tags = false;
  bool keep_raw = false;  // fill DecodeResult::raw (store_raw_reports)
  // TWR exchanges are checked with core's ranging (the engine's formula), so that one the engine
  // would refuse is rejected in the reply, with core's reason.
  core::TwrFormula twr_formula = core::TwrFormula::kAsymmetric;
  IngestLimits limits;
};

// Decodes one body. `ndjson` forces one report per line (Content-Type application/x-ndjson);
// otherwise the body is one object or an array, and a body with several top-level JSON lines is
// taken as NDJSON too.
DecodeResult DecodeReports(std::string_view body, bool ndjson, const DecodeContext& context);

// {"accepted": N, "rejected": [{"index": I, "error": "..."}]}
std::string IngestReplyJson(std::size_t accepted, const std::vector<RejectedReport>& rejected);

// {"error": "...", "code": "..."} (CONTRACT.md section 5).
std::string ErrorJson(std::string_view message, std::string_view code);

// A JSON array of Fix objects, encoded by core's AppendFixJson (the one Fix encoder).
std::string FixesJson(const std::vector<core::Fix>& fixes);

// The ZoneStats object of CONTRACT.md section 3.
std::string ZoneStatsJson(const core::ZoneStats& stats);

// The `item` object of GET /api/v1/tags/{id}.
std::string ItemJson(const core::ItemEstimate& item);

}  // namespace rtls::server
