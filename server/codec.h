// The ingest codec (CONTRACT.md section 2): ingest bodies -> core::Measurement; the answers' JSON
// is written in server/wire.h. Decoding validates report by report and names the bad field, so one
// bad report never stops the others. Stateless and thread safe: parsing runs on the connection
// threads.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

#include "core/engine.h"
#include "core/fix.h"
#include "core/measurement.h"
#include "core/site.h"
#include "server/wire.h"  // the answers' JSON (IngestReplyJson, ErrorJson, ...)

namespace rtls::server {

// Limits of one ingest body (one HTTP request or one WebSocket frame) and of the values in it
// (issue #7). Whole-body limits answer 4xx; value limits reject the one report, naming the field.
struct IngestLimits {
  std::size_t max_body_bytes = 4u << 20;  // bytes; larger bodies are 413
  std::size_t max_reports = 10000;        // reports per body; more is 413
  std::size_t max_entries = 32;           // ranges / arrivals / pairs in one report
  // JSON nesting (a report is 3 deep, a body of them 4): deeper is 400 too_deep for an object or
  // array body, a rejected line for NDJSON. Bounds the DOM parser's memory on hostile bodies.
  std::size_t max_depth = 16;
  // JSON values (objects, arrays, scalars) in one report, counted on the text before it is parsed:
  // more rejects the report (a report has ~10 + 8 per entry). Bounds the DOM a hostile report
  // builds (issue #19: a 4 MB array of `{}` took ~170 MB as one DOM).
  std::size_t max_values_per_report = 4096;
  double max_distance_m = 1000.0;  // ranges[].d and |pairs[].dd|; UWB reaches ~300 m at most
  double min_power_dbm = -200.0;   // rssi and fp_rssi outside [min, max] are not DW1000 powers
  double max_power_dbm = 30.0;
  // twr intervals in `dwt` ticks: |value| below 2^40 (the DW1000's 40-bit counter).
  double max_ticks = 1099511627776.0;
  // Measurement time `t` against the receive clock: more than this ahead or behind is rejected
  // (a gateway with a wrong clock); 0 = no check.
  double max_future_s = 0.0;
  double max_past_s = 0.0;
};

struct RejectedReport {
  std::size_t index = 0;  // position of the report in the body (0 for a single object)
  std::string error;      // "[3].ranges[1].d: expected a finite number"
};

enum class DecodeError {
  kNone,
  kNotJson,         // nothing in the body parses as JSON: 400 invalid_json
  kNotReports,      // JSON, but neither an object nor an array of them: 400 invalid_body
  kTooLarge,        // body bytes over the limit: 413 too_large
  kTooManyReports,  // more reports than the limit: 413 too_many_reports
  kTooDeep          // JSON nested deeper than max_depth: 400 too_deep
};

struct DecodeResult {
  DecodeError error = DecodeError::kNone;
  std::string message;                          // why, when error != kNone
  std::vector<core::Measurement> measurements;  // the accepted reports, in body order
  // Accepted `anchor_ranges` reports (v1.1), in body order; not in `measurements` (they go to the
  // anchors' survey store, not the engine). total = measurements + anchor_ranges + rejected.
  std::vector<core::AnchorRangeReport> anchor_ranges;
  std::vector<std::size_t> anchor_ranges_index;  // each one's position in the body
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
  // The fast scanner for the common shapes (off: the DOM path alone; tests compare the two).
  bool fast_path = true;
};

// Decodes one body. `ndjson` forces one report per line (Content-Type application/x-ndjson);
// otherwise the body is one object or an array, and a body with several top-level JSON lines is
// taken as NDJSON too. `recv_time` (s since the UNIX epoch, the receive clock) is what
// max_future_s / max_past_s compare `t` with; 0 skips those checks.
// The common shapes (ranges and twr reports) take a fast scanner; anything it does not accept
// goes through the nlohmann DOM path, which is the reference and writes every error message.
DecodeResult DecodeReports(std::string_view body, bool ndjson, const DecodeContext& context,
                           double recv_time = 0.0);

}  // namespace rtls::server
