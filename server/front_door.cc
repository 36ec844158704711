#include "server/front_door.h"

#include <algorithm>
#include <cctype>

namespace rtls::server {
namespace {

char Lower(char c) { return static_cast<char>(std::tolower(static_cast<unsigned char>(c))); }

bool EqualsNoCase(std::string_view a, std::string_view b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    if (Lower(a[i]) != Lower(b[i])) return false;
  }
  return true;
}

std::string LowerCopy(std::string_view s) {
  std::string out(s);
  for (char& c : out) c = Lower(c);
  return out;
}

std::string_view Trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t')) s.remove_suffix(1);
  return s;
}

// RFC 9110 tchar.
bool IsTokenChar(char c) {
  if (std::isalnum(static_cast<unsigned char>(c))) return true;
  switch (c) {
    case '!':
    case '#':
    case '$':
    case '%':
    case '&':
    case '\'':
    case '*':
    case '+':
    case '-':
    case '.':
    case '^':
    case '_':
    case '`':
    case '|':
    case '~':
      return true;
    default:
      return false;
  }
}

bool IsToken(std::string_view s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), IsTokenChar);
}

bool StartsWith(std::string_view s, std::string_view prefix) {
  return s.size() >= prefix.size() && s.substr(0, prefix.size()) == prefix;
}

HeadVerdict Refuse(HeadVerdict v, int status, std::string message, std::string code) {
  v.status = status;
  v.message = std::move(message);
  v.code = std::move(code);
  v.body_bytes = 0;
  v.expect_at = std::string_view::npos;
  return v;
}

}  // namespace

bool TakesBody(std::string_view method, std::string_view path) {
  const bool body_method =
      method == "POST" || method == "PUT" || method == "PATCH" || method == "DELETE";
  return body_method && (StartsWith(path, "/api/") || StartsWith(path, "/v2/"));
}

bool IsJsonMediaType(std::string_view content_type) {
  const std::string type = LowerCopy(Trim(content_type.substr(0, content_type.find(';'))));
  if (type == "application/json" || type == "application/x-ndjson" ||
      type == "application/ndjson") {
    return true;
  }
  const std::size_t slash = type.find('/');
  return slash != std::string::npos && slash > 0 && type.size() > 5 &&
         type.compare(type.size() - 5, 5, "+json") == 0 && IsToken(type.substr(0, slash));
}

std::string HostOf(std::string_view authority) {
  authority = Trim(authority);
  if (!authority.empty() && authority.front() == '[') {
    const std::size_t close = authority.find(']');
    return LowerCopy(
        authority.substr(0, close == std::string_view::npos ? authority.size() : close + 1));
  }
  return LowerCopy(authority.substr(0, authority.find(':')));
}

HeadVerdict CheckHead(std::string_view head, const FrontDoorLimits& limits) {
  HeadVerdict v;
  if (head.size() > limits.max_head_bytes) {
    return Refuse(v, 431, "head: larger than " + std::to_string(limits.max_head_bytes) + " bytes",
                  "headers_too_large");
  }
  // Lines, each without its LF and an optional CR before it.
  std::size_t pos = 0;
  auto next_line = [&](std::string_view* line) {
    if (pos >= head.size()) return false;
    std::size_t end = head.find('\n', pos);
    if (end == std::string_view::npos) end = head.size();
    std::string_view l = head.substr(pos, end - pos);
    if (!l.empty() && l.back() == '\r') l.remove_suffix(1);
    pos = end + 1;
    *line = l;
    return true;
  };

  std::string_view line;
  if (!next_line(&line) || line.empty())
    return Refuse(v, 400, "request line: missing", "bad_request");
  // METHOD SP target SP HTTP/1.x
  const std::size_t sp1 = line.find(' ');
  const std::size_t sp2 = sp1 == std::string_view::npos ? sp1 : line.find(' ', sp1 + 1);
  if (sp2 == std::string_view::npos || line.find(' ', sp2 + 1) != std::string_view::npos) {
    return Refuse(v, 400, "request line: expected \"METHOD target HTTP/1.1\"", "bad_request");
  }
  const std::string_view method = line.substr(0, sp1);
  const std::string_view target = line.substr(sp1 + 1, sp2 - sp1 - 1);
  const std::string_view version = line.substr(sp2 + 1);
  if (!IsToken(method))
    return Refuse(v, 400, "request line: the method is not a token", "bad_request");
  if (target.empty()) return Refuse(v, 400, "request line: no target", "bad_request");
  if (version != "HTTP/1.1" && version != "HTTP/1.0") {
    return Refuse(v, 505, "request line: only HTTP/1.0 and HTTP/1.1 are served", "http_version");
  }
  for (char c : target) {
    if (static_cast<unsigned char>(c) <= 0x20 || c == 0x7f) {
      return Refuse(v, 400, "request line: a control character in the target", "bad_request");
    }
  }
  v.method = std::string(method);
  v.path = std::string(target.substr(0, target.find('?')));

  std::size_t lines = 0;
  int content_lengths = 0;
  int hosts = 0;
  bool transfer_encoding = false;
  bool chunked = false;
  std::string_view content_length;
  std::string_view content_encoding;
  std::string_view content_type;
  std::string_view host;
  bool has_content_type = false;
  std::size_t expect_at = std::string_view::npos;
  while (next_line(&line)) {
    if (line.empty()) break;  // the blank line: the head ends
    if (++lines > limits.max_header_lines) {
      return Refuse(v, 431,
                    "head: more than " + std::to_string(limits.max_header_lines) + " header lines",
                    "headers_too_large");
    }
    if (line.front() == ' ' || line.front() == '\t') {
      return Refuse(v, 400, "head: folded header lines are not accepted", "bad_request");
    }
    const std::size_t colon = line.find(':');
    if (colon == std::string_view::npos || !IsToken(line.substr(0, colon))) {
      return Refuse(v, 400, "head: expected \"name: value\" header lines", "bad_request");
    }
    const std::string_view name = line.substr(0, colon);
    const std::string_view value = Trim(line.substr(colon + 1));
    for (char c : value) {
      if ((static_cast<unsigned char>(c) < 0x20 && c != '\t') || c == 0x7f) {
        return Refuse(v, 400, std::string(name) + ": a control character in the value",
                      "bad_request");
      }
    }
    if (EqualsNoCase(name, "Content-Length")) {
      ++content_lengths;
      content_length = value;
    } else if (EqualsNoCase(name, "Transfer-Encoding")) {
      transfer_encoding = true;
      if (EqualsNoCase(value, "chunked")) chunked = true;
    } else if (EqualsNoCase(name, "Content-Encoding")) {
      if (!EqualsNoCase(value, "identity")) content_encoding = value;
    } else if (EqualsNoCase(name, "Content-Type")) {
      has_content_type = true;
      content_type = value;
    } else if (EqualsNoCase(name, "Host")) {
      ++hosts;
      host = value;
    } else if (EqualsNoCase(name, "Expect")) {
      if (!EqualsNoCase(value, "100-continue")) {
        return Refuse(v, 417, "Expect: only 100-continue is understood", "expectation_failed");
      }
      expect_at = static_cast<std::size_t>(name.data() - head.data());
    }
  }

  // Framing first: what a proxy in front could read differently must not pass.
  if (transfer_encoding && content_lengths > 0) {
    return Refuse(v, 400, "Transfer-Encoding: not with Content-Length", "bad_framing");
  }
  if (content_lengths > 1)
    return Refuse(v, 400, "Content-Length: given more than once", "bad_framing");
  if (hosts > 1) return Refuse(v, 400, "Host: given more than once", "bad_request");
  std::size_t length = 0;
  if (content_lengths == 1) {
    if (content_length.empty() || content_length.size() > 15 ||
        !std::all_of(content_length.begin(), content_length.end(),
                     [](char c) { return c >= '0' && c <= '9'; })) {
      return Refuse(v, 400, "Content-Length: expected a decimal number of bytes", "bad_framing");
    }
    length = static_cast<std::size_t>(std::stoull(std::string(content_length)));
  }
  if (!limits.allowed_hosts.empty()) {
    const std::string name = HostOf(host);
    const bool allowed =
        std::any_of(limits.allowed_hosts.begin(), limits.allowed_hosts.end(),
                    [&name](const std::string& h) { return EqualsNoCase(h, name); });
    if (!allowed) {
      return Refuse(v, 421, "Host: \"" + name + "\" is not one of http.allowed_hosts",
                    "misdirected_request");
    }
  }
  if (transfer_encoding) {
    if (chunked) {
      return Refuse(v, 411,
                    "Transfer-Encoding: chunked bodies are not accepted, send Content-Length",
                    "length_required");
    }
    return Refuse(v, 501, "Transfer-Encoding: not implemented", "not_implemented");
  }
  if (!content_encoding.empty()) {
    return Refuse(v, 415, "Content-Encoding: request bodies are accepted uncompressed only",
                  "unsupported_media_type");
  }
  // httplib reads a POST, PUT, PATCH or PRI without Content-Length until the connection closes.
  if (content_lengths == 0 &&
      (method == "POST" || method == "PUT" || method == "PATCH" || method == "PRI")) {
    return Refuse(v, 411, "Content-Length: required on " + std::string(method), "length_required");
  }
  if (length > 0 && !TakesBody(method, v.path)) {
    return Refuse(v, 413, "body: " + std::string(method) + " " + v.path + " takes no body",
                  "too_large");
  }
  if (length > limits.max_body_bytes) {
    return Refuse(v, 413,
                  "body: larger than the limit of " + std::to_string(limits.max_body_bytes) +
                      " bytes (limits.max_body_bytes)",
                  "too_large");
  }
  if (length > 0 && (!has_content_type || !IsJsonMediaType(content_type))) {
    return Refuse(v, 415,
                  "Content-Type: expected application/json or application/x-ndjson, got \"" +
                      std::string(content_type.substr(0, 64)) + "\"",
                  "unsupported_media_type");
  }
  v.body_bytes = length;
  if (length > 0) v.expect_at = expect_at;
  return v;
}

}  // namespace rtls::server
