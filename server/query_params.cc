#include "server/query_params.h"

#include <charconv>
#include <cmath>
#include <set>
#include <system_error>

#include "core/site.h"
#include "server/wire.h"

namespace rtls::server {
namespace {

// Reads the parameters of one endpoint: each at most once, unknown ones refused.
class ParamReader {
 public:
  ParamReader(const QueryParams& params, std::set<std::string_view> known, QueryError* error)
      : params_(params), known_(std::move(known)), error_(error) {}

  // Refuses unknown and repeated names; call first.
  bool CheckNames() {
    std::set<std::string_view> seen;
    for (const auto& [name, value] : params_) {
      if (!name.empty() && name[0] == '_') continue;
      if (known_.count(name) == 0) {
        std::string expected;
        for (std::string_view k : known_)
          expected += (expected.empty() ? "" : ", ") + std::string(k);
        return Fail(name, "unknown parameter (expected " + expected + ")");
      }
      if (!seen.insert(name).second) return Fail(name, "given more than once");
    }
    return true;
  }

  const std::string* Find(std::string_view name) const {
    for (const auto& [n, v] : params_) {
      if (n == name) return &v;
    }
    return nullptr;
  }

  bool Number(std::string_view name, double* out) {
    const std::string* v = Find(name);
    if (v == nullptr) return true;
    if (!ParseFiniteNumber(*v, out)) {
      return Fail(name, "expected a finite number (seconds since the UNIX epoch)");
    }
    return true;
  }

  bool Fail(std::string_view name, const std::string& message) {
    error_->param = Printable(name);
    error_->message = error_->param + ": " + message;
    return false;
  }

 private:
  // A name as it may be shown: at most 64 bytes, printable ASCII only (others as '?': a client's
  // bytes need not be UTF-8, and the error must stay valid JSON; found by query_fuzz).
  static std::string Printable(std::string_view name) {
    std::string out(name.substr(0, 64));
    for (char& c : out) {
      if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
    }
    return out;
  }

  const QueryParams& params_;
  const std::set<std::string_view> known_;
  QueryError* error_;
};

bool FromTo(ParamReader& r, double* from, double* to) {
  if (!r.Number("from", from) || !r.Number("to", to)) return false;
  if (*from > *to) return r.Fail("from", "later than to");
  return true;
}

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::string Decode(std::string_view s) {
  std::string out;
  out.reserve(s.size());
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '+') {
      out.push_back(' ');
    } else if (s[i] == '%' && i + 2 < s.size() && HexValue(s[i + 1]) >= 0 &&
               HexValue(s[i + 2]) >= 0) {
      out.push_back(static_cast<char>(HexValue(s[i + 1]) * 16 + HexValue(s[i + 2])));
      i += 2;
    } else {
      out.push_back(s[i]);
    }
  }
  return out;
}

}  // namespace

std::string QueryError::Json() const { return BadParameterJson(message, param); }

bool ParseFiniteNumber(std::string_view text, double* out) {
  if (text.empty()) return false;
  // from_chars: locale-independent, no leading spaces or '+'; the rest must be a plain decimal
  // (it also reads "inf", "nan" and hex digits after "0x" as 0: refused below).
  for (char c : text) {
    if (!((c >= '0' && c <= '9') || c == '-' || c == '+' || c == '.' || c == 'e' || c == 'E')) {
      return false;
    }
  }
  double d = 0.0;
  const auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), d);
  if (ec != std::errc() || end != text.data() + text.size() || !std::isfinite(d)) return false;
  *out = d;
  return true;
}

bool ParseBoundedInt(std::string_view text, long min, long max, long* out) {
  if (text.empty() || text.size() > 18) return false;
  long n = 0;
  for (char c : text) {
    if (c < '0' || c > '9') return false;
    n = n * 10 + (c - '0');
  }
  if (n < min || n > max) return false;
  *out = n;
  return true;
}

bool ParseTagList(std::string_view text, std::size_t max_count, std::vector<std::string>* out,
                  std::string* why) {
  std::vector<std::string> tags;
  std::size_t start = 0;
  for (;;) {
    std::size_t comma = text.find(',', start);
    if (comma == std::string_view::npos) comma = text.size();
    const std::string_view tag = text.substr(start, comma - start);
    if (tags.size() == max_count) {
      *why = "more than " + std::to_string(max_count) + " tag ids";
      return false;
    }
    if (!core::IsValidId(tag)) {
      std::string shown(tag.substr(0, 64));
      for (char& c : shown) {
        if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
      }
      *why = tag.empty()
                 ? "empty tag id at position " + std::to_string(tags.size() + 1)
                 : "\"" + shown + "\" is not a tag id (1-64 characters from [A-Za-z0-9._:-])";
      return false;
    }
    tags.emplace_back(tag);
    if (comma == text.size()) break;
    start = comma + 1;
  }
  *out = std::move(tags);
  return true;
}

bool ParseTrackQuery(const QueryParams& params, TrackQuery* out, QueryError* error) {
  ParamReader r(params, {"from", "to", "limit"}, error);
  TrackQuery q;
  if (!r.CheckNames() || !FromTo(r, &q.from, &q.to)) return false;
  if (const std::string* v = r.Find("limit")) {
    long limit = 0;
    if (!ParseBoundedInt(*v, 1, kMaxTrackLimit, &limit)) {
      return r.Fail("limit", "expected an integer in 1.." + std::to_string(kMaxTrackLimit));
    }
    q.limit = static_cast<int>(limit);
  }
  *out = q;
  return true;
}

bool ParseExportQuery(const QueryParams& params, ExportQuery* out, QueryError* error) {
  ParamReader r(params, {"tags", "from", "to", "format", "smoothed"}, error);
  ExportQuery q;
  if (!r.CheckNames() || !FromTo(r, &q.from, &q.to)) return false;
  if (const std::string* v = r.Find("format")) {
    const std::optional<db::ExportFormat> format = db::ParseExportFormat(*v);
    if (!format) return r.Fail("format", "expected csv, geojson or ndjson");
    q.format = *format;
  }
  if (const std::string* v = r.Find("tags")) {
    std::string why;
    if (!ParseTagList(*v, kMaxExportTags, &q.tags, &why)) return r.Fail("tags", why);
  }
  if (const std::string* v = r.Find("smoothed")) {
    if (*v != "0" && *v != "1") return r.Fail("smoothed", "expected 0 or 1");
    q.smoothed = *v == "1";
  }
  *out = std::move(q);
  return true;
}

bool ParseAccuracyGridQuery(const QueryParams& params, AccuracyGridQuery* out, QueryError* error) {
  ParamReader r(params, {"step", "zone"}, error);
  AccuracyGridQuery q;
  if (!r.CheckNames()) return false;
  if (const std::string* v = r.Find("zone")) {
    if (!core::IsValidId(*v)) {
      return r.Fail("zone", "expected a zone id (1-64 characters from [A-Za-z0-9._:-])");
    }
    q.zone = *v;
  }
  q.step = q.zone.empty() ? 0.5 : 1.0;
  if (const std::string* v = r.Find("step")) {
    if (!ParseFiniteNumber(*v, &q.step) || q.step < kMinGridStep || q.step > kMaxGridStep) {
      return r.Fail("step", "expected metres between 0.25 and 10");
    }
  }
  *out = std::move(q);
  return true;
}

QueryParams SplitQueryString(std::string_view query) {
  QueryParams out;
  std::size_t start = 0;
  while (start <= query.size()) {
    std::size_t amp = query.find('&', start);
    if (amp == std::string_view::npos) amp = query.size();
    const std::string_view part = query.substr(start, amp - start);
    if (!part.empty()) {
      const std::size_t eq = part.find('=');
      if (eq == std::string_view::npos) {
        out.emplace_back(Decode(part), std::string());
      } else {
        out.emplace_back(Decode(part.substr(0, eq)), Decode(part.substr(eq + 1)));
      }
    }
    start = amp + 1;
  }
  return out;
}

}  // namespace rtls::server
