#include "core/fix_json.h"

#include <charconv>
#include <cmath>
#include <cstdio>
#include <limits>

namespace rtls::core {

void AppendJsonString(std::string_view s, std::string* out) {
  out->push_back('"');
  std::size_t run = 0;  // start of the current stretch that needs no escape
  for (std::size_t i = 0; i < s.size(); ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c >= 0x20 && c != '"' && c != '\\') continue;
    out->append(s.data() + run, i - run);
    run = i + 1;
    switch (c) {
      case '"':
        out->append("\\\"");
        break;
      case '\\':
        out->append("\\\\");
        break;
      case '\n':
        out->append("\\n");
        break;
      case '\r':
        out->append("\\r");
        break;
      case '\t':
        out->append("\\t");
        break;
      default: {
        char buf[8];
        std::snprintf(buf, sizeof buf, "\\u%04x", static_cast<unsigned>(c));
        out->append(buf);
      }
    }
  }
  out->append(s.data() + run, s.size() - run);
  out->push_back('"');
}

void AppendJsonNumber(double v, std::string* out) {
  if (!std::isfinite(v)) {
    out->append("null");  // JSON has no NaN or infinity
    return;
  }
  // Shortest round-trip text, exact on read-back. Plain decimals in the range positions,
  // covariances and times live in (0.0009, not 9e-04); exponents outside it, where plain would be
  // long (both are valid JSON).
  char buf[64];
  const double a = std::fabs(v);
  const bool plain = a == 0.0 || (a >= 1e-7 && a < 1e17);
  const auto res = plain ? std::to_chars(buf, buf + sizeof buf, v, std::chars_format::fixed)
                         : std::to_chars(buf, buf + sizeof buf, v);
  out->append(buf, res.ptr);
}

bool HasSigmaZ(const Fix& fix) {
  const double zz = fix.cov(2, 2);
  return std::isfinite(zz) && zz >= std::numeric_limits<double>::min();
}

void AppendFixJson(const Fix& fix, std::string* out) {
  out->append("{\"tag\":");
  AppendJsonString(fix.tag, out);
  out->append(",\"t\":");
  AppendJsonNumber(fix.t, out);
  out->append(",\"x\":");
  AppendJsonNumber(fix.pos.x(), out);
  out->append(",\"y\":");
  AppendJsonNumber(fix.pos.y(), out);
  out->append(",\"z\":");
  AppendJsonNumber(fix.pos.z(), out);
  if (HasSigmaZ(fix)) {
    out->append(",\"sigma_z\":");
    AppendJsonNumber(std::sqrt(fix.cov(2, 2)), out);
  }
  out->append(",\"cov\":[");
  AppendJsonNumber(fix.cov(0, 0), out);
  out->push_back(',');
  AppendJsonNumber(fix.cov(0, 1), out);
  out->push_back(',');
  AppendJsonNumber(fix.cov(1, 1), out);
  out->append("],\"zone\":");
  if (fix.zone.empty()) {
    out->append("null");
  } else {
    AppendJsonString(fix.zone, out);
  }
  out->append(",\"anchors\":");
  char buf[16];
  const auto res = std::to_chars(buf, buf + sizeof buf, fix.anchors);
  out->append(buf, res.ptr);
  out->append(",\"rejected\":[");
  for (std::size_t i = 0; i < fix.rejected.size(); ++i) {
    if (i > 0) out->push_back(',');
    AppendJsonString(fix.rejected[i], out);
  }
  out->append("],\"residual\":");
  AppendJsonNumber(fix.residual, out);
  out->append(",\"source\":\"");
  out->append(FixSourceName(fix.source));
  out->append(fix.filtered ? "\",\"filtered\":true" : "\",\"filtered\":false");
  AppendFixItemJson(fix, out);
  out->push_back('}');
}

void AppendFixItemJson(const Fix& fix, std::string* out) {
  if (fix.item_state.empty()) return;
  out->append(",\"item\":{\"state\":");
  AppendJsonString(fix.item_state, out);
  out->append(",\"level\":");
  if (fix.item_level) {
    char buf[16];
    const auto res = std::to_chars(buf, buf + sizeof buf, *fix.item_level);
    out->append(buf, res.ptr);
  } else {
    out->append("null");
  }
  out->push_back('}');
}

std::string FixToJson(const Fix& fix) {
  std::string out;
  out.reserve(256);
  AppendFixJson(fix, &out);
  return out;
}

}  // namespace rtls::core
