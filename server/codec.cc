#include "server/codec.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <set>
#include <utility>

#include <nlohmann/json.hpp>

#include "core/fix_json.h"
#include "core/ranging.h"

namespace rtls::server {
namespace {

using core::AppendJsonNumber;
using core::AppendJsonString;
using nlohmann::json;

// A report's validation failure: the path of the bad field and the reason.
struct FieldError {
  std::string path;
  std::string reason;
};

class ReportDecoder {
 public:
  explicit ReportDecoder(const DecodeContext& context) : context_(context) {}

  // Decodes one report object; on failure fills `error` and returns false.
  bool Decode(const json& report, core::Measurement* out, FieldError* error) {
    error_ = error;
    if (!report.is_object()) return Fail("", "expected a report object");
    const auto type_it = report.find("type");
    if (type_it == report.end()) return Fail("type", "missing (ranges, twr or tdoa)");
    if (!type_it->is_string()) return Fail("type", "expected a string (ranges, twr or tdoa)");
    const std::string& type = type_it->get_ref<const std::string&>();
    if (type == "ranges") {
      core::RangeEpoch epoch;
      if (!DecodeRanges(report, &epoch)) return false;
      *out = std::move(epoch);
      return true;
    }
    if (type == "twr") {
      core::TwrExchange twr;
      if (!DecodeTwr(report, &twr)) return false;
      *out = std::move(twr);
      return true;
    }
    if (type == "tdoa") {
      core::TdoaBlink blink;
      if (!DecodeTdoa(report, &blink)) return false;
      *out = std::move(blink);
      return true;
    }
    return Fail("type", "unknown report type \"" + Clip(type) + "\" (ranges, twr or tdoa)");
  }

 private:
  bool Fail(std::string path, std::string reason) {
    error_->path = std::move(path);
    error_->reason = std::move(reason);
    return false;
  }

  static std::string Clip(const std::string& s) {
    return s.size() <= 64 ? s : s.substr(0, 64) + "...";
  }

  bool Number(const json& obj, const char* key, const std::string& path, double* out) {
    const auto it = obj.find(key);
    if (it == obj.end()) return Fail(path, "missing");
    return NumberValue(*it, path, out);
  }

  bool NumberValue(const json& v, const std::string& path, double* out) {
    if (!v.is_number()) return Fail(path, "expected a finite number");
    const double d = v.get<double>();
    if (!std::isfinite(d)) return Fail(path, "expected a finite number");
    *out = d;
    return true;
  }

  bool OptionalNumber(const json& obj, const char* key, const std::string& path,
                      std::optional<double>* out) {
    const auto it = obj.find(key);
    if (it == obj.end() || it->is_null()) return true;
    double d = 0.0;
    if (!NumberValue(*it, path, &d)) return false;
    *out = d;
    return true;
  }

  bool Id(const json& obj, const char* key, const std::string& path, std::string* out) {
    const auto it = obj.find(key);
    if (it == obj.end()) return Fail(path, "missing");
    if (!it->is_string()) return Fail(path, "expected an id string");
    const std::string& s = it->get_ref<const std::string&>();
    if (!core::IsValidId(s)) return Fail(path, "expected an id of 1-64 characters from [A-Za-z0-9._:-]");
    *out = s;
    return true;
  }

  bool Tag(const json& obj, std::string* out) {
    if (!Id(obj, "tag", "tag", out)) return false;
    if (context_.strict_tags && context_.site != nullptr && context_.site->FindTag(*out) == nullptr) {
      return Fail("tag", "unknown tag \"" + *out + "\" (the server runs with strict_tags)");
    }
    return true;
  }

  bool Anchor(const json& obj, const char* key, const std::string& path, std::string* out) {
    if (!Id(obj, key, path, out)) return false;
    if (context_.site != nullptr && context_.site->AnchorIndex(*out) < 0) {
      return Fail(path, "unknown anchor \"" + *out + "\"");
    }
    return true;
  }

  bool Time(const json& obj, double* out) {
    if (!Number(obj, "t", "t", out)) return false;
    if (*out < 0.0) return Fail("t", "expected seconds since the UNIX epoch (>= 0)");
    return true;
  }

  // The entries array `key`: present, an array, 1..max_entries long.
  const json* Entries(const json& obj, const char* key) {
    const auto it = obj.find(key);
    if (it == obj.end()) {
      Fail(key, "missing");
      return nullptr;
    }
    if (!it->is_array()) {
      Fail(key, "expected an array");
      return nullptr;
    }
    if (it->empty()) {
      Fail(key, "expected at least one entry");
      return nullptr;
    }
    if (it->size() > context_.limits.max_entries) {
      Fail(key, "at most " + std::to_string(context_.limits.max_entries) + " entries");
      return nullptr;
    }
    return &*it;
  }

  static std::string Item(const char* key, std::size_t i, const char* field) {
    return std::string(key) + "[" + std::to_string(i) + "]." + field;
  }

  bool DecodeRanges(const json& r, core::RangeEpoch* epoch) {
    if (!Tag(r, &epoch->tag) || !Time(r, &epoch->t)) return false;
    const json* ranges = Entries(r, "ranges");
    if (ranges == nullptr) return false;
    std::set<std::string> seen;
    epoch->ranges.reserve(ranges->size());
    for (std::size_t i = 0; i < ranges->size(); ++i) {
      const json& e = (*ranges)[i];
      if (!e.is_object()) return Fail("ranges[" + std::to_string(i) + "]", "expected an object");
      core::Range range;
      if (!Anchor(e, "anchor", Item("ranges", i, "anchor"), &range.anchor)) return false;
      if (!seen.insert(range.anchor).second) {
        return Fail(Item("ranges", i, "anchor"), "anchor \"" + range.anchor + "\" given twice");
      }
      if (!Number(e, "d", Item("ranges", i, "d"), &range.d)) return false;
      if (range.d < 0.0) return Fail(Item("ranges", i, "d"), "expected a distance >= 0 m");
      if (!OptionalNumber(e, "rssi", Item("ranges", i, "rssi"), &range.rssi)) return false;
      if (!OptionalNumber(e, "fp_rssi", Item("ranges", i, "fp_rssi"), &range.fp_rssi)) return false;
      epoch->ranges.push_back(std::move(range));
    }
    return true;
  }

  bool DecodeTwr(const json& r, core::TwrExchange* twr) {
    if (!Tag(r, &twr->tag) || !Anchor(r, "anchor", "anchor", &twr->anchor) || !Time(r, &twr->t)) {
      return false;
    }
    const auto unit = r.find("unit");
    if (unit == r.end()) return Fail("unit", "missing (s or dwt)");
    if (!unit->is_string()) return Fail("unit", "expected \"s\" or \"dwt\"");
    const std::string& u = unit->get_ref<const std::string&>();
    if (u == "s") {
      twr->unit = core::TimeUnit::kSeconds;
    } else if (u == "dwt") {
      twr->unit = core::TimeUnit::kDwTicks;
    } else {
      return Fail("unit", "expected \"s\" or \"dwt\", got \"" + Clip(u) + "\"");
    }
    if (!Number(r, "ra", "ra", &twr->ra) || !Number(r, "db", "db", &twr->db)) return false;
    if (!OptionalNumber(r, "rb", "rb", &twr->rb) || !OptionalNumber(r, "da", "da", &twr->da)) {
      return false;
    }
    if (twr->rb.has_value() != twr->da.has_value()) {
      return Fail(twr->rb ? "da" : "rb", "missing (rb and da come together: double-sided)");
    }
    // Core's ranging is the authority on what an exchange means (counter wrap, clock offsets).
    const core::TwrRange range = core::ComputeTwrRange(*twr, context_.twr_formula);
    if (!range.ok()) {
      std::string message = range.status.message();
      if (message.rfind("twr.", 0) == 0) message.erase(0, 4);
      const std::size_t colon = message.find(": ");
      if (colon != std::string::npos && colon < 16) {
        return Fail(message.substr(0, colon), message.substr(colon + 2));
      }
      return Fail("", message);
    }
    return true;
  }

  bool DecodeTdoa(const json& r, core::TdoaBlink* blink) {
    if (!Tag(r, &blink->tag) || !Time(r, &blink->t)) return false;
    const auto seq = r.find("seq");
    if (seq != r.end() && !seq->is_null()) {
      if (!seq->is_number_integer() || seq->get<std::int64_t>() < 0 ||
          seq->get<std::int64_t>() > 0xFFFFFFFFLL) {
        return Fail("seq", "expected an integer 0..4294967295");
      }
      blink->seq = static_cast<std::uint32_t>(seq->get<std::int64_t>());
    }
    const bool has_arrivals = r.contains("arrivals");
    const bool has_pairs = r.contains("pairs");
    if (has_arrivals == has_pairs) {
      return Fail(has_arrivals ? "pairs" : "arrivals",
                  has_arrivals ? "give arrivals or pairs, not both" : "missing (arrivals or pairs)");
    }
    if (has_arrivals) {
      const json* arrivals = Entries(r, "arrivals");
      if (arrivals == nullptr) return false;
      std::set<std::string> seen;
      for (std::size_t i = 0; i < arrivals->size(); ++i) {
        const json& e = (*arrivals)[i];
        if (!e.is_object()) return Fail("arrivals[" + std::to_string(i) + "]", "expected an object");
        core::TdoaArrival a;
        if (!Anchor(e, "anchor", Item("arrivals", i, "anchor"), &a.anchor)) return false;
        if (!seen.insert(a.anchor).second) {
          return Fail(Item("arrivals", i, "anchor"), "anchor \"" + a.anchor + "\" given twice");
        }
        if (!Number(e, "toa", Item("arrivals", i, "toa"), &a.toa)) return false;
        blink->arrivals.push_back(std::move(a));
      }
      return true;
    }
    const json* pairs = Entries(r, "pairs");
    if (pairs == nullptr) return false;
    for (std::size_t i = 0; i < pairs->size(); ++i) {
      const json& e = (*pairs)[i];
      if (!e.is_object()) return Fail("pairs[" + std::to_string(i) + "]", "expected an object");
      core::TdoaPair p;
      if (!Anchor(e, "a", Item("pairs", i, "a"), &p.a)) return false;
      if (!Anchor(e, "b", Item("pairs", i, "b"), &p.b)) return false;
      if (p.a == p.b) return Fail(Item("pairs", i, "b"), "the same anchor as a");
      if (!Number(e, "dd", Item("pairs", i, "dd"), &p.dd)) return false;
      blink->pairs.push_back(std::move(p));
    }
    return true;
  }

  const DecodeContext& context_;
  FieldError* error_ = nullptr;
};

void DecodeOne(ReportDecoder* decoder, const json& report, std::size_t index, bool keep_raw,
               DecodeResult* out) {
  core::Measurement m;
  FieldError error;
  if (decoder->Decode(report, &m, &error)) {
    out->measurements.push_back(std::move(m));
    if (keep_raw) out->raw.push_back(report.dump());
  } else {
    std::string message = "[" + std::to_string(index) + "]";
    if (!error.path.empty()) message += "." + error.path;
    message += ": " + error.reason;
    out->rejected.push_back({index, std::move(message)});
  }
}

bool IsBlank(std::string_view s) {
  for (char c : s) {
    if (c != ' ' && c != '\t' && c != '\r' && c != '\n') return false;
  }
  return true;
}

// Splits NDJSON into its non-blank lines.
std::vector<std::string_view> Lines(std::string_view body) {
  std::vector<std::string_view> lines;
  std::size_t start = 0;
  while (start <= body.size()) {
    std::size_t end = body.find('\n', start);
    if (end == std::string_view::npos) end = body.size();
    std::string_view line = body.substr(start, end - start);
    if (!IsBlank(line)) lines.push_back(line);
    start = end + 1;
  }
  return lines;
}

void DecodeNdjson(const std::vector<std::string_view>& lines, const DecodeContext& context,
                  DecodeResult* out) {
  if (lines.size() > context.limits.max_reports) {
    out->error = DecodeError::kTooManyReports;
    out->message = "body: " + std::to_string(lines.size()) + " reports, at most " +
                   std::to_string(context.limits.max_reports) + " per body";
    return;
  }
  ReportDecoder decoder(context);
  std::size_t parsed = 0;
  for (std::size_t i = 0; i < lines.size(); ++i) {
    json report = json::parse(lines[i].begin(), lines[i].end(), nullptr, false);
    if (report.is_discarded()) {
      out->rejected.push_back({i, "[" + std::to_string(i) + "]: line is not valid JSON"});
      continue;
    }
    ++parsed;
    DecodeOne(&decoder, report, i, context.keep_raw, out);
  }
  out->total = lines.size();
  if (parsed == 0) {
    out->error = DecodeError::kNotJson;
    out->message = "body: not JSON (no line of the NDJSON body parses)";
    out->rejected.clear();
  }
}

}  // namespace

DecodeResult DecodeReports(std::string_view body, bool ndjson, const DecodeContext& context) {
  DecodeResult out;
  if (body.size() > context.limits.max_body_bytes) {
    out.error = DecodeError::kTooLarge;
    out.message = "body: " + std::to_string(body.size()) + " bytes, at most " +
                  std::to_string(context.limits.max_body_bytes);
    return out;
  }
  if (ndjson) {
    DecodeNdjson(Lines(body), context, &out);
    return out;
  }
  json doc = json::parse(body.begin(), body.end(), nullptr, false);
  if (doc.is_discarded()) {
    // Several top-level values, one a line, are NDJSON even without its Content-Type.
    std::vector<std::string_view> lines = Lines(body);
    if (lines.size() > 1) {
      DecodeNdjson(lines, context, &out);
      return out;
    }
    out.error = DecodeError::kNotJson;
    out.message = "body: not JSON";
    return out;
  }
  ReportDecoder decoder(context);
  if (doc.is_object()) {
    out.total = 1;
    DecodeOne(&decoder, doc, 0, context.keep_raw, &out);
    return out;
  }
  if (!doc.is_array()) {
    out.error = DecodeError::kNotReports;
    out.message = "body: expected a report object, an array of them, or NDJSON";
    return out;
  }
  if (doc.size() > context.limits.max_reports) {
    out.error = DecodeError::kTooManyReports;
    out.message = "body: " + std::to_string(doc.size()) + " reports, at most " +
                  std::to_string(context.limits.max_reports) + " per body";
    return out;
  }
  out.total = doc.size();
  out.measurements.reserve(doc.size());
  for (std::size_t i = 0; i < doc.size(); ++i) DecodeOne(&decoder, doc[i], i, context.keep_raw, &out);
  return out;
}

std::string IngestReplyJson(std::size_t accepted, const std::vector<RejectedReport>& rejected) {
  std::string out = "{\"accepted\":" + std::to_string(accepted) + ",\"rejected\":[";
  for (std::size_t i = 0; i < rejected.size(); ++i) {
    if (i > 0) out.push_back(',');
    out += "{\"index\":" + std::to_string(rejected[i].index) + ",\"error\":";
    AppendJsonString(rejected[i].error, &out);
    out.push_back('}');
  }
  out += "]}";
  return out;
}

std::string ErrorJson(std::string_view message, std::string_view code) {
  std::string out = "{\"error\":";
  AppendJsonString(message, &out);
  out += ",\"code\":";
  AppendJsonString(code, &out);
  out.push_back('}');
  return out;
}

std::string FixesJson(const std::vector<core::Fix>& fixes) {
  std::string out = "[";
  out.reserve(fixes.size() * 200 + 2);
  for (std::size_t i = 0; i < fixes.size(); ++i) {
    if (i > 0) out.push_back(',');
    core::AppendFixJson(fixes[i], &out);
  }
  out.push_back(']');
  return out;
}

std::string ZoneStatsJson(const core::ZoneStats& s) {
  std::string out = "{\"predicted\":{\"rmse\":";
  AppendJsonNumber(s.predicted_rmse, &out);
  out += ",\"cep95\":";
  AppendJsonNumber(s.predicted_cep95, &out);
  out += "},\"measured\":{\"n\":" + std::to_string(s.measured.n) + ",\"mean\":";
  AppendJsonNumber(s.measured.mean, &out);
  out += ",\"rmse\":";
  AppendJsonNumber(s.measured.rmse, &out);
  out += ",\"cep50\":";
  AppendJsonNumber(s.measured.cep50, &out);
  out += ",\"cep95\":";
  AppendJsonNumber(s.measured.cep95, &out);
  out += ",\"within\":{";
  for (std::size_t i = 0; i < s.measured.within.size(); ++i) {
    if (i > 0) out.push_back(',');
    // Keys as the contract writes them: "0.08", "0.15".
    char key[32];
    std::snprintf(key, sizeof(key), "%g", s.measured.within[i].first);
    AppendJsonString(key, &out);
    out.push_back(':');
    AppendJsonNumber(s.measured.within[i].second, &out);
  }
  out += "}},\"live\":{\"fixes_per_s\":";
  AppendJsonNumber(s.fixes_per_s, &out);
  out += ",\"residual_rms\":";
  AppendJsonNumber(s.residual_rms, &out);
  out += ",\"outlier_share\":";
  AppendJsonNumber(s.outlier_share, &out);
  out += "}}";
  return out;
}

std::string ItemJson(const core::ItemEstimate& item) {
  std::string out = "{\"pos\":[";
  AppendJsonNumber(item.pos.x(), &out);
  out.push_back(',');
  AppendJsonNumber(item.pos.y(), &out);
  out.push_back(',');
  AppendJsonNumber(item.pos.z(), &out);
  out += "],\"sigma\":";
  AppendJsonNumber(item.sigma, &out);
  out += ",\"since\":";
  AppendJsonNumber(item.since, &out);
  out += ",\"shelf\":";
  if (item.shelf.empty()) {
    out += "null";
  } else {
    AppendJsonString(item.shelf, &out);
  }
  out += ",\"zone\":";
  if (item.zone.empty()) {
    out += "null";
  } else {
    AppendJsonString(item.zone, &out);
  }
  out.push_back('}');
  return out;
}

}  // namespace rtls::server
