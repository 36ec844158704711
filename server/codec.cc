#include "server/codec.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <set>
#include <utility>

#include "core/ranging.h"

namespace rtls::server {
namespace {

using nlohmann::json;

// A report's validation failure: the path of the bad field and the reason.
struct FieldError {
  std::string path;
  std::string reason;
};

class ReportDecoder {
 public:
  ReportDecoder(const DecodeContext& context, double recv_time)
      : context_(context), recv_time_(recv_time) {}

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

  // `anchor_ranges` (v1.1): {"type": "anchor_ranges", "anchor", "t", "ranges": [{"anchor", "d"}]}.
  bool DecodeAnchorRanges(const json& r, core::AnchorRangeReport* out, FieldError* error) {
    error_ = error;
    if (!Anchor(r, "anchor", "anchor", &out->anchor)) return false;
    if (!Time(r, &out->t)) return false;
    const json* ranges = Entries(r, "ranges");
    if (ranges == nullptr) return false;
    out->ranges.reserve(ranges->size());
    for (std::size_t i = 0; i < ranges->size(); ++i) {
      const json& e = (*ranges)[i];
      if (!e.is_object()) return Fail("ranges[" + std::to_string(i) + "]", "expected an object");
      core::Range range;
      if (!Anchor(e, "anchor", Item("ranges", i, "anchor"), &range.anchor)) return false;
      if (range.anchor == out->anchor) {
        return Fail(Item("ranges", i, "anchor"), "an anchor's range to itself");
      }
      for (const core::Range& seen : out->ranges) {
        if (seen.anchor == range.anchor) {
          return Fail(Item("ranges", i, "anchor"), "anchor \"" + range.anchor + "\" given twice");
        }
      }
      if (!Number(e, "d", Item("ranges", i, "d"), &range.d)) return false;
      if (!(range.d > 0.0)) return Fail(Item("ranges", i, "d"), "expected a distance > 0 m");
      if (range.d > context_.limits.max_distance_m) {
        return Fail(Item("ranges", i, "d"),
                    Fmt("expected a distance <= %g m (limits.max_distance_m)",
                        context_.limits.max_distance_m));
      }
      out->ranges.push_back(std::move(range));
    }
    return true;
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
    if (!core::IsValidId(s))
      return Fail(path, "expected an id of 1-64 characters from [A-Za-z0-9._:-]");
    *out = s;
    return true;
  }

  bool Tag(const json& obj, std::string* out) {
    if (!Id(obj, "tag", "tag", out)) return false;
    if (context_.strict_tags && context_.site != nullptr &&
        context_.site->FindTag(*out) == nullptr) {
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
    const IngestLimits& l = context_.limits;
    if (recv_time_ > 0.0 && l.max_future_s > 0.0 && *out > recv_time_ + l.max_future_s) {
      return Fail("t", Fmt("more than %g s ahead of the server clock (limits.max_future_s)",
                           l.max_future_s));
    }
    if (recv_time_ > 0.0 && l.max_past_s > 0.0 && *out < recv_time_ - l.max_past_s) {
      return Fail("t",
                  Fmt("more than %g s behind the server clock (limits.max_past_s)", l.max_past_s));
    }
    return true;
  }

  static std::string Fmt(const char* format, double v) {
    char buf[128];
    std::snprintf(buf, sizeof buf, format, v);
    return buf;
  }

  // rssi / fp_rssi: optional, and a plausible power where given.
  bool Power(const json& obj, const char* key, const std::string& path,
             std::optional<double>* out) {
    if (!OptionalNumber(obj, key, path, out)) return false;
    const IngestLimits& l = context_.limits;
    if (*out && (**out < l.min_power_dbm || **out > l.max_power_dbm)) {
      char buf[96];
      std::snprintf(buf, sizeof buf, "expected a power in dBm, %g..%g", l.min_power_dbm,
                    l.max_power_dbm);
      return Fail(path, buf);
    }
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
      if (range.d > context_.limits.max_distance_m) {
        return Fail(Item("ranges", i, "d"),
                    Fmt("expected a distance <= %g m (limits.max_distance_m)",
                        context_.limits.max_distance_m));
      }
      if (!Power(e, "rssi", Item("ranges", i, "rssi"), &range.rssi)) return false;
      if (!Power(e, "fp_rssi", Item("ranges", i, "fp_rssi"), &range.fp_rssi)) return false;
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
    if (twr->unit == core::TimeUnit::kDwTicks) {
      const std::pair<const char*, double> intervals[] = {{"ra", twr->ra},
                                                          {"db", twr->db},
                                                          {"rb", twr->rb.value_or(0.0)},
                                                          {"da", twr->da.value_or(0.0)}};
      for (const auto& [name, v] : intervals) {
        if (std::fabs(v) >= context_.limits.max_ticks) {
          return Fail(name, Fmt("expected DW1000 ticks, |value| < %.0f (a 40-bit counter)",
                                context_.limits.max_ticks));
        }
      }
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
      return Fail(has_arrivals ? "pairs" : "arrivals", has_arrivals
                                                           ? "give arrivals or pairs, not both"
                                                           : "missing (arrivals or pairs)");
    }
    if (has_arrivals) {
      const json* arrivals = Entries(r, "arrivals");
      if (arrivals == nullptr) return false;
      std::set<std::string> seen;
      for (std::size_t i = 0; i < arrivals->size(); ++i) {
        const json& e = (*arrivals)[i];
        if (!e.is_object())
          return Fail("arrivals[" + std::to_string(i) + "]", "expected an object");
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
      if (std::fabs(p.dd) > context_.limits.max_distance_m) {
        return Fail(Item("pairs", i, "dd"), Fmt("expected |dd| <= %g m (limits.max_distance_m)",
                                                context_.limits.max_distance_m));
      }
      blink->pairs.push_back(std::move(p));
    }
    return true;
  }

  const DecodeContext& context_;
  const double recv_time_;
  FieldError* error_ = nullptr;
};

// --- The fast path ---
// A strict scanner for the report shapes gateways send: `ranges` and `twr` reports with the
// contract's keys, plain numbers and ids without escapes. It either produces exactly what the DOM
// path (ReportDecoder) accepts for that text, or gives up, and the DOM path decodes the report and
// writes the exact error. Anything unusual gives up: escapes or non-ASCII bytes in strings,
// nested values under unknown keys, duplicate keys, tdoa reports, invalid JSON, a failed check.
// About 10x cheaper than building the DOM (bench/ingest_bench).
class FastScanner {
 public:
  FastScanner(const char* p, const char* end) : p_(p), end_(end) {}

  void Ws() {
    while (p_ < end_ && (*p_ == ' ' || *p_ == '\t' || *p_ == '\n' || *p_ == '\r')) ++p_;
  }
  bool Eat(char c) {
    Ws();
    if (p_ < end_ && *p_ == c) {
      ++p_;
      return true;
    }
    return false;
  }
  bool AtEnd() {
    Ws();
    return p_ == end_;
  }
  const char* pos() const { return p_; }

  bool String(std::string_view* out) {
    Ws();
    if (p_ >= end_ || *p_ != '"') return false;
    const char* start = ++p_;
    while (p_ < end_) {
      const unsigned char c = static_cast<unsigned char>(*p_);
      if (c == '"') {
        *out = std::string_view(start, static_cast<std::size_t>(p_ - start));
        ++p_;
        return true;
      }
      if (c < 0x20 || c == '\\' || c >= 0x80) return false;
      ++p_;
    }
    return false;
  }

  // A number in JSON's grammar, read as nlohmann reads it (correctly rounded; "-0" is 0). Gives up
  // on one beyond the double range (the DOM path refuses it).
  bool Number(double* out, bool* integer = nullptr) {
    Ws();
    const char* start = p_;
    if (p_ < end_ && *p_ == '-') ++p_;
    if (p_ >= end_) return false;
    if (*p_ == '0') {
      ++p_;
    } else if (*p_ >= '1' && *p_ <= '9') {
      while (p_ < end_ && *p_ >= '0' && *p_ <= '9') ++p_;
    } else {
      return false;
    }
    bool is_integer = true;
    if (p_ < end_ && *p_ == '.') {
      is_integer = false;
      if (!Digits()) return false;
    }
    if (p_ < end_ && (*p_ == 'e' || *p_ == 'E')) {
      is_integer = false;
      ++p_;
      if (p_ < end_ && (*p_ == '+' || *p_ == '-')) ++p_;
      --p_;  // Digits() steps over the character before the digits
      if (!Digits()) return false;
    }
    if (!Exact(start, p_, out)) {
      const auto res = std::from_chars(start, p_, *out);
      if (res.ec != std::errc() || res.ptr != p_ || !std::isfinite(*out)) return false;
    }
    if (is_integer && *out == 0.0) *out = 0.0;
    if (integer != nullptr) *integer = is_integer;
    return true;
  }

  bool Null() { return Literal("null"); }

  // Clinger's fast path: a plain decimal with at most 15 significant digits is an exact integer
  // m divided by an exact power of ten, and IEEE division rounds correctly, so m / 10^k is the
  // correctly rounded value from_chars would give (at a fraction of its cost). False otherwise.
  static bool Exact(const char* p, const char* end, double* out) {
    static constexpr double kPow10[] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                        1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                        1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};
    const bool negative = *p == '-';
    if (negative) ++p;
    std::uint64_t m = 0;
    int digits = 0, fraction = -1;
    for (; p < end; ++p) {
      if (*p == '.') {
        fraction = 0;
        continue;
      }
      if (*p < '0' || *p > '9') return false;  // an exponent: from_chars
      if (m != 0 || *p != '0') ++digits;
      if (digits > 15) return false;
      m = m * 10 + static_cast<std::uint64_t>(*p - '0');
      if (fraction >= 0) ++fraction;
    }
    if (fraction > 22) return false;
    double v = static_cast<double>(m);
    if (fraction > 0) v /= kPow10[fraction];
    *out = negative ? -v : v;
    return true;
  }

  // A scalar under a key the decoder does not use (the DOM path ignores those keys too).
  bool SkipScalar() {
    Ws();
    if (p_ >= end_) return false;
    std::string_view s;
    double d = 0.0;
    switch (*p_) {
      case '"':
        return String(&s);
      case 't':
        return Literal("true");
      case 'f':
        return Literal("false");
      case 'n':
        return Literal("null");
      default:
        return Number(&d);
    }
  }

 private:
  // Steps over the current character and then one or more digits.
  bool Digits() {
    ++p_;
    const char* start = p_;
    while (p_ < end_ && *p_ >= '0' && *p_ <= '9') ++p_;
    return p_ > start;
  }
  bool Literal(std::string_view lit) {
    Ws();
    if (static_cast<std::size_t>(end_ - p_) < lit.size() ||
        std::string_view(p_, lit.size()) != lit) {
      return false;
    }
    p_ += lit.size();
    return true;
  }

  const char* p_;
  const char* end_;
};

class FastDecoder {
 public:
  FastDecoder(const DecodeContext& context, double recv_time)
      : context_(context), recv_time_(recv_time) {}

  // One report object at the scanner; true when it decoded into `out` (the scanner is then past
  // the object). False: give up, the caller decodes that text with the DOM path.
  bool Report(FastScanner* s, core::Measurement* out) {
    if (!s->Eat('{')) return false;
    std::string_view type, tag, anchor, unit;
    double t = 0.0, ra = 0.0, db = 0.0;
    std::optional<double> rb, da;
    unsigned seen = 0;  // bit per key: a duplicate key gives up (nlohmann keeps the last one)
    ranges_.clear();
    if (s->Eat('}')) return false;
    do {
      std::string_view key;
      if (!s->String(&key) || !s->Eat(':')) return false;
      const int k = KeyIndex(key);
      if (k >= 0) {
        if (seen & (1u << k)) return false;
        seen |= 1u << k;
      }
      bool ok = true;
      switch (k) {
        case kType:
          ok = s->String(&type);
          break;
        case kTag:
          ok = s->String(&tag);
          break;
        case kAnchor:
          ok = s->String(&anchor);
          break;
        case kUnit:
          ok = s->String(&unit);
          break;
        case kT:
          ok = s->Number(&t);
          break;
        case kRa:
          ok = s->Number(&ra);
          break;
        case kDb:
          ok = s->Number(&db);
          break;
        case kRb:
          ok = OptionalNumber(s, &rb);
          break;
        case kDa:
          ok = OptionalNumber(s, &da);
          break;
        case kRanges:
          ok = Ranges(s);
          break;
        case kOther:
          return false;  // tdoa keys: the DOM path
        default:
          ok = s->SkipScalar();
          break;
      }
      if (!ok) return false;
    } while (s->Eat(','));
    if (!s->Eat('}')) return false;
    if (!(seen & (1u << kType)) || !(seen & (1u << kTag)) || !(seen & (1u << kT))) return false;
    if (!CheckTag(tag) || !CheckTime(t)) return false;
    if (type == "ranges") {
      if (!(seen & (1u << kRanges)) || ranges_.empty()) return false;
      core::RangeEpoch epoch;
      epoch.tag.assign(tag.data(), tag.size());
      epoch.t = t;
      epoch.ranges.reserve(ranges_.size());
      for (std::size_t i = 0; i < ranges_.size(); ++i) {
        const FastRange& r = ranges_[i];
        if (!CheckAnchor(r.anchor)) return false;
        for (std::size_t j = 0; j < i; ++j) {
          if (ranges_[j].anchor == r.anchor) return false;
        }
        const IngestLimits& l = context_.limits;
        if (r.d < 0.0 || r.d > l.max_distance_m) return false;
        if (r.rssi && (*r.rssi < l.min_power_dbm || *r.rssi > l.max_power_dbm)) return false;
        if (r.fp_rssi && (*r.fp_rssi < l.min_power_dbm || *r.fp_rssi > l.max_power_dbm))
          return false;
        core::Range range;
        range.anchor.assign(r.anchor.data(), r.anchor.size());
        range.d = r.d;
        range.rssi = r.rssi;
        range.fp_rssi = r.fp_rssi;
        epoch.ranges.push_back(std::move(range));
      }
      *out = std::move(epoch);
      return true;
    }
    if (type == "twr") {
      const unsigned needed = (1u << kAnchor) | (1u << kUnit) | (1u << kRa) | (1u << kDb);
      if ((seen & needed) != needed || !CheckAnchor(anchor)) return false;
      core::TwrExchange twr;
      if (unit == "s") {
        twr.unit = core::TimeUnit::kSeconds;
      } else if (unit == "dwt") {
        twr.unit = core::TimeUnit::kDwTicks;
      } else {
        return false;
      }
      if (rb.has_value() != da.has_value()) return false;
      if (twr.unit == core::TimeUnit::kDwTicks) {
        const double m = context_.limits.max_ticks;
        if (std::fabs(ra) >= m || std::fabs(db) >= m || std::fabs(rb.value_or(0.0)) >= m ||
            std::fabs(da.value_or(0.0)) >= m) {
          return false;
        }
      }
      twr.tag.assign(tag.data(), tag.size());
      twr.anchor.assign(anchor.data(), anchor.size());
      twr.t = t;
      twr.ra = ra;
      twr.db = db;
      twr.rb = rb;
      twr.da = da;
      if (!core::ComputeTwrRange(twr, context_.twr_formula).ok()) return false;
      *out = std::move(twr);
      return true;
    }
    return false;
  }

 private:
  enum Key { kType, kTag, kAnchor, kUnit, kT, kRa, kDb, kRb, kDa, kRanges, kOther, kUnknown };

  struct FastRange {
    std::string_view anchor;
    double d = 0.0;
    std::optional<double> rssi;
    std::optional<double> fp_rssi;
  };

  static int KeyIndex(std::string_view key) {
    static constexpr std::pair<std::string_view, int> kKeys[] = {
        {"type", kType},  {"tag", kTag},       {"anchor", kAnchor}, {"unit", kUnit},
        {"t", kT},        {"ra", kRa},         {"db", kDb},         {"rb", kRb},
        {"da", kDa},      {"ranges", kRanges}, {"seq", kOther},     {"arrivals", kOther},
        {"pairs", kOther}};
    for (const auto& [name, index] : kKeys) {
      if (key == name) return index;
    }
    return kUnknown;
  }

  static bool OptionalNumber(FastScanner* s, std::optional<double>* out) {
    if (s->Null()) return true;
    double d = 0.0;
    if (!s->Number(&d)) return false;
    *out = d;
    return true;
  }

  bool Ranges(FastScanner* s) {
    if (!s->Eat('[')) return false;
    if (s->Eat(']')) return true;  // empty: fails later (DOM: "expected at least one entry")
    do {
      if (ranges_.size() >= context_.limits.max_entries || !s->Eat('{')) return false;
      FastRange r;
      unsigned seen = 0;
      if (s->Eat('}')) return false;
      do {
        std::string_view key;
        if (!s->String(&key) || !s->Eat(':')) return false;
        int k = 4;
        if (key == "anchor")
          k = 0;
        else if (key == "d")
          k = 1;
        else if (key == "rssi")
          k = 2;
        else if (key == "fp_rssi")
          k = 3;
        if (k < 4) {
          if (seen & (1u << k)) return false;
          seen |= 1u << k;
        }
        bool ok = true;
        switch (k) {
          case 0:
            ok = s->String(&r.anchor);
            break;
          case 1:
            ok = s->Number(&r.d);
            break;
          case 2:
            ok = OptionalNumber(s, &r.rssi);
            break;
          case 3:
            ok = OptionalNumber(s, &r.fp_rssi);
            break;
          default:
            ok = s->SkipScalar();
            break;
        }
        if (!ok) return false;
      } while (s->Eat(','));
      if (!s->Eat('}') || (seen & 3u) != 3u) return false;
      ranges_.push_back(r);
    } while (s->Eat(','));
    return s->Eat(']');
  }

  bool CheckTag(std::string_view tag) const {
    if (!core::IsValidId(tag)) return false;
    if (context_.strict_tags && context_.site != nullptr &&
        context_.site->FindTag(std::string(tag)) == nullptr) {
      return false;
    }
    return true;
  }

  bool CheckAnchor(std::string_view anchor) const {
    if (!core::IsValidId(anchor)) return false;
    if (context_.site == nullptr) return true;
    for (const core::Anchor& a : context_.site->anchors) {
      if (a.id == anchor) return true;
    }
    return false;
  }

  bool CheckTime(double t) const {
    if (t < 0.0) return false;
    const IngestLimits& l = context_.limits;
    if (recv_time_ > 0.0 && l.max_future_s > 0.0 && t > recv_time_ + l.max_future_s) return false;
    if (recv_time_ > 0.0 && l.max_past_s > 0.0 && t < recv_time_ - l.max_past_s) return false;
    return true;
  }

  const DecodeContext& context_;
  const double recv_time_;
  std::vector<FastRange> ranges_;  // scratch, reused across reports
};

// The fast path on one whole text holding one report object (an NDJSON line, a one-report body).
bool FastOne(FastDecoder* decoder, std::string_view text, core::Measurement* out) {
  FastScanner s(text.data(), text.data() + text.size());
  return decoder->Report(&s, out) && s.AtEnd();
}

// The deepest nesting of `text` ({ and [ outside strings); stops counting past `limit`.
std::size_t Depth(std::string_view text, std::size_t limit) {
  std::size_t depth = 0, max_depth = 0;
  bool in_string = false;
  for (std::size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (in_string) {
      if (c == '\\') {
        ++i;
      } else if (c == '"') {
        in_string = false;
      }
      continue;
    }
    if (c == '"') {
      in_string = true;
    } else if (c == '{' || c == '[') {
      if (++depth > max_depth) {
        max_depth = depth;
        if (max_depth > limit) break;
      }
    } else if ((c == '}' || c == ']') && depth > 0) {
      --depth;
    }
  }
  return max_depth;
}

// An upper bound of the JSON values in `text` (objects, arrays, scalars: containers + commas + 1
// outside strings), counted without parsing; stops counting past `limit`.
std::size_t ValuesIn(std::string_view text, std::size_t limit) {
  std::size_t values = 1;
  bool in_string = false;
  for (std::size_t i = 0; i < text.size() && values <= limit; ++i) {
    const char c = text[i];
    if (in_string) {
      if (c == '\\') {
        ++i;
      } else if (c == '"') {
        in_string = false;
      }
    } else if (c == '"') {
      in_string = true;
    } else if (c == '{' || c == '[' || c == ',') {
      ++values;
    }
  }
  return values;
}

// A body that is one JSON array, split into its elements' texts without parsing (strings and
// brackets are followed; each element is parsed on its own afterwards, so a malformed one is
// found then). False when the text is not one array, bracket for bracket, with only whitespace
// after it. `count` is every element; `elements` holds the first `keep` of them.
bool ArrayElements(std::string_view body, std::size_t keep, std::vector<std::string_view>* elements,
                   std::size_t* count) {
  std::size_t i = 0;
  const auto blank = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; };
  while (i < body.size() && blank(body[i])) ++i;
  if (i == body.size() || body[i] != '[') return false;
  std::vector<char> open{'['};
  std::size_t start = ++i;
  bool in_string = false;
  bool any = false;  // a non-blank byte since `start`
  *count = 0;
  elements->clear();
  const auto element = [&](std::size_t end) {
    ++*count;
    if (elements->size() < keep) elements->push_back(body.substr(start, end - start));
  };
  for (; i < body.size(); ++i) {
    const char c = body[i];
    if (in_string) {
      if (c == '\\') {
        ++i;
      } else if (c == '"') {
        in_string = false;
      }
      continue;
    }
    if (!blank(c) && !(open.size() == 1 && (c == ',' || c == ']'))) any = true;
    if (c == '"') {
      in_string = true;
    } else if (c == '{' || c == '[') {
      open.push_back(c);
    } else if (c == '}' || c == ']') {
      if (open.back() != (c == '}' ? '{' : '[')) return false;
      open.pop_back();
      if (open.empty()) {
        if (any || *count > 0) element(i);  // "[]" has none; "[1,]" an empty last one
        break;
      }
    } else if (c == ',' && open.size() == 1) {
      element(i);
      start = i + 1;
      any = false;
    }
  }
  if (!open.empty()) return false;
  for (++i; i < body.size(); ++i) {
    if (!blank(body[i])) return false;
  }
  return true;
}

// The text is one object, bracket for bracket, with only whitespace around it (its content is
// not checked).
bool OneObject(std::string_view text) {
  const auto blank = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; };
  std::size_t i = 0;
  while (i < text.size() && blank(text[i])) ++i;
  if (i == text.size() || text[i] != '{') return false;
  std::size_t depth = 0;
  bool in_string = false;
  for (; i < text.size(); ++i) {
    const char c = text[i];
    if (in_string) {
      if (c == '\\') {
        ++i;
      } else if (c == '"') {
        in_string = false;
      }
    } else if (c == '"') {
      in_string = true;
    } else if (c == '{' || c == '[') {
      ++depth;
    } else if ((c == '}' || c == ']') && --depth == 0) {
      break;
    }
  }
  if (depth != 0 || i == text.size()) return false;
  for (++i; i < text.size(); ++i) {
    if (!blank(text[i])) return false;
  }
  return true;
}

std::string TooManyValues(std::size_t index, std::size_t limit) {
  return "[" + std::to_string(index) + "]: more than " + std::to_string(limit) +
         " JSON values in one report (limits.max_values_per_report)";
}

bool IsAnchorRanges(const json& report) {
  if (!report.is_object()) return false;
  const auto it = report.find("type");
  return it != report.end() && it->is_string() &&
         it->get_ref<const std::string&>() == "anchor_ranges";
}

void DecodeOne(ReportDecoder* decoder, const json& report, std::size_t index, bool keep_raw,
               DecodeResult* out) {
  core::Measurement m;
  core::AnchorRangeReport anchor_ranges;
  FieldError error;
  if (IsAnchorRanges(report)) {
    if (decoder->DecodeAnchorRanges(report, &anchor_ranges, &error)) {
      out->anchor_ranges.push_back(std::move(anchor_ranges));
      out->anchor_ranges_index.push_back(index);
      return;
    }
  } else if (decoder->Decode(report, &m, &error)) {
    out->measurements.push_back(std::move(m));
    if (keep_raw) out->raw.push_back(report.dump());
    return;
  }
  {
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
                  double recv_time, DecodeResult* out) {
  if (lines.size() > context.limits.max_reports) {
    out->error = DecodeError::kTooManyReports;
    out->message = "body: " + std::to_string(lines.size()) + " reports, at most " +
                   std::to_string(context.limits.max_reports) + " per body";
    return;
  }
  ReportDecoder decoder(context, recv_time);
  FastDecoder fast(context, recv_time);
  const bool use_fast = context.fast_path && !context.keep_raw;
  out->measurements.reserve(lines.size());
  std::size_t parsed = 0;
  for (std::size_t i = 0; i < lines.size(); ++i) {
    if (use_fast) {
      core::Measurement m;
      if (FastOne(&fast, lines[i], &m)) {
        out->measurements.push_back(std::move(m));
        ++parsed;
        continue;
      }
    }
    if (Depth(lines[i], context.limits.max_depth) > context.limits.max_depth) {
      out->rejected.push_back({i, "[" + std::to_string(i) + "]: nested deeper than " +
                                      std::to_string(context.limits.max_depth) + " levels"});
      ++parsed;
      continue;
    }
    if (ValuesIn(lines[i], context.limits.max_values_per_report) >
        context.limits.max_values_per_report) {
      out->rejected.push_back({i, TooManyValues(i, context.limits.max_values_per_report)});
      ++parsed;
      continue;
    }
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

// The fast path on an object or array body; false when any of it needs the DOM path.
bool FastBody(std::string_view body, const DecodeContext& context, double recv_time,
              DecodeResult* out) {
  FastDecoder fast(context, recv_time);
  FastScanner s(body.data(), body.data() + body.size());
  std::vector<core::Measurement> measurements;
  if (!s.Eat('[')) {
    core::Measurement m;
    if (!fast.Report(&s, &m) || !s.AtEnd()) return false;
    out->total = 1;
    out->measurements.push_back(std::move(m));
    return true;
  }
  if (!s.Eat(']')) {
    do {
      if (measurements.size() >= context.limits.max_reports) return false;
      core::Measurement m;
      if (!fast.Report(&s, &m)) return false;
      measurements.push_back(std::move(m));
    } while (s.Eat(','));
    if (!s.Eat(']')) return false;
  }
  if (!s.AtEnd()) return false;
  out->total = measurements.size();
  out->measurements = std::move(measurements);
  return true;
}

}  // namespace

DecodeResult DecodeReports(std::string_view body, bool ndjson, const DecodeContext& context,
                           double recv_time) {
  DecodeResult out;
  if (body.size() > context.limits.max_body_bytes) {
    out.error = DecodeError::kTooLarge;
    out.message = "body: " + std::to_string(body.size()) + " bytes, at most " +
                  std::to_string(context.limits.max_body_bytes);
    return out;
  }
  if (ndjson) {
    DecodeNdjson(Lines(body), context, recv_time, &out);
    return out;
  }
  if (context.fast_path && !context.keep_raw && FastBody(body, context, recv_time, &out))
    return out;
  out = DecodeResult();
  if (Depth(body, context.limits.max_depth) > context.limits.max_depth) {
    out.error = DecodeError::kTooDeep;
    out.message = "body: JSON nested deeper than " + std::to_string(context.limits.max_depth) +
                  " levels (limits.max_depth)";
    return out;
  }
  // Counted before anything is parsed, and each report parsed on its own: the DOM held at a time
  // is one report's, bounded by max_values_per_report.
  const std::size_t max_values = context.limits.max_values_per_report;
  const auto not_json = [&] {
    // Several top-level values, one a line, are NDJSON even without its Content-Type.
    std::vector<std::string_view> lines = Lines(body);
    out = DecodeResult();
    if (lines.size() > 1) {
      DecodeNdjson(lines, context, recv_time, &out);
      return out;
    }
    out.error = DecodeError::kNotJson;
    out.message = "body: not JSON";
    return out;
  };
  ReportDecoder decoder(context, recv_time);
  std::vector<std::string_view> elements;
  std::size_t count = 0;
  if (ArrayElements(body, context.limits.max_reports, &elements, &count)) {
    if (count > context.limits.max_reports) {
      out.error = DecodeError::kTooManyReports;
      out.message = "body: " + std::to_string(count) + " reports, at most " +
                    std::to_string(context.limits.max_reports) +
                    " per body (limits.max_reports_per_body)";
      return out;
    }
    out.total = count;
    out.measurements.reserve(count);
    for (std::size_t i = 0; i < elements.size(); ++i) {
      if (ValuesIn(elements[i], max_values) > max_values) {
        out.rejected.push_back({i, TooManyValues(i, max_values)});
        continue;
      }
      const json report = json::parse(elements[i].begin(), elements[i].end(), nullptr, false);
      if (report.is_discarded()) return not_json();  // the body is not JSON after all
      DecodeOne(&decoder, report, i, context.keep_raw, &out);
    }
    return out;
  }
  // Not one array: one report object, or NDJSON, or not JSON. A text of more values than a report
  // may hold is not parsed whole (a line of it may be, as NDJSON).
  if (ValuesIn(body, max_values) > max_values) {
    if (!OneObject(body)) return not_json();
    out.total = 1;
    out.rejected.push_back({0, TooManyValues(0, max_values)});
    return out;
  }
  json doc = json::parse(body.begin(), body.end(), nullptr, false);
  if (doc.is_discarded()) return not_json();
  if (doc.is_object()) {
    out.total = 1;
    DecodeOne(&decoder, doc, 0, context.keep_raw, &out);
    return out;
  }
  out.error = DecodeError::kNotReports;
  out.message = "body: expected a report object, an array of them, or NDJSON";
  return out;
}

}  // namespace rtls::server
