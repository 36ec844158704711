// The front door of the REST port (issue #19): what a request head must be before httplib reads
// anything of it. The connection loop (http_connections.h) buffers a whole head, asks CheckHead,
// and either answers the refusal itself and closes, or buffers the whole body (Content-Length
// bytes, within a minimum rate) before a worker and httplib see the request. So httplib never
// decompresses a body, never reads a chunked or unbounded body, never parses an oversized head
// and never waits on a slow client.
//
// The rules are per path class, not per route, so that routes added later (omlox /v2, admin
// routes) get them without a line of their own:
//  - a body only on POST/PUT/PATCH/DELETE under /api/ and /v2/ (TakesBody), with Content-Length
//    (no Transfer-Encoding, no Content-Encoding), at most max_body_bytes, of a JSON media type
//    (application/json, application/x-ndjson, application/ndjson, */*+json);
//  - strict framing: one Content-Length of digits only, never with Transfer-Encoding; header
//    lines "name: value" with a token name and no folding; at most one Host, and one of
//    allowed_hosts where that list is set.
// Pure (no I/O, no clock): fuzzed by tests/fuzz/front_door_fuzz.cc.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

namespace rtls::server {

struct FrontDoorLimits {
  std::size_t max_head_bytes = 64 * 1024;  // request line and headers, with the blank line
  std::size_t max_header_lines = 100;
  std::size_t max_body_bytes = 4u << 20;
  // Host names (without port) the server answers to; empty: any. Against DNS rebinding.
  std::vector<std::string> allowed_hosts;
};

// Whether `method` on `path` may carry a request body (the path class above).
bool TakesBody(std::string_view method, std::string_view path);

// True for the media types a body may have (parameters such as "; charset=utf-8" ignored).
bool IsJsonMediaType(std::string_view content_type);

struct HeadVerdict {
  int status = 0;       // 0: accepted; otherwise the answer, after which the connection closes
  std::string message;  // names the header ("Content-Encoding: ...")
  std::string code;     // the error JSON's code
  std::size_t body_bytes = 0;  // Content-Length of an accepted request (0: none)
  // "Expect: 100-continue" on an accepted request with a body: the offset of the header's name in
  // the head (the caller answers 100 itself and renames the header so httplib does not again).
  std::size_t expect_at = std::string_view::npos;
  std::string method;
  std::string path;  // the target before '?'
};

// `head`: one request head, from the request line to the blank line that ends it (CRLF or LF).
HeadVerdict CheckHead(std::string_view head, const FrontDoorLimits& limits);

// The host part of a Host header value or of an Origin's authority, lower case, without the port
// ("[::1]:8080" -> "[::1]", "Map.Example:80" -> "map.example").
std::string HostOf(std::string_view authority);

}  // namespace rtls::server
