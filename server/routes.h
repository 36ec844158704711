// The REST handlers, one registration function per resource, each in its own file
// (server/<resource>_routes.cc). HttpServer (http_server.cc) keeps the front door (auth, CORS,
// error and exception answers) and calls every Register*Routes once at start. Internal to the
// server library: the only header besides http_server.cc that includes httplib.
//
// Adding a route: a function `void RegisterFooRoutes(const RouteContext& rc)` in a new
// server/foo_routes.cc, declared here, and one line in HttpServer's Routes(). Its answers are
// written by a function of server/wire.h (or omlox_wire.h), never by hand, and the route and its
// shape go into docs/api/openapi.json.
#pragma once

#include <chrono>
#include <functional>
#include <string>
#include <string_view>

#include "server/http_connections.h"
#include "server/http_server.h"
#include "server/httplib_include.h"
#include "server/query_params.h"
#include "server/wire.h"

namespace rtls::server {

// What a handler may use; lives as long as the HTTP server.
struct RouteContext {
  httplib::Server* svr = nullptr;
  const HttpContext* ctx = nullptr;
  const ConnectionServer* connections = nullptr;  // its counters, for /metrics
  std::function<int()> http_port;                 // the bound port, for /api/v1/config
};

// How long a handler waits for an engine query before answering 503 busy.
constexpr auto kQueryTimeout = std::chrono::milliseconds(5000);

void SendJson(httplib::Response& res, int status, std::string body);
// {"error","code"} with `status`.
void SendError(httplib::Response& res, int status, std::string_view message, std::string_view code);
// The query's (name, value) pairs in their order, decoded (query_params.h checks them).
QueryParams Params(const httplib::Request& req);

void RegisterReportRoutes(const RouteContext& rc);  // POST /api/v1/reports
void RegisterSiteRoutes(const RouteContext& rc);    // GET /api/v1/site
void RegisterTagRoutes(const RouteContext& rc);     // /api/v1/positions, /tags, /tags/{id}, track
void RegisterZoneRoutes(const RouteContext& rc);    // GET /api/v1/zones
void RegisterExportRoutes(const RouteContext& rc);  // GET /api/v1/export
void RegisterConfigRoutes(const RouteContext& rc);  // GET /api/v1/config
void RegisterLoginRoutes(const RouteContext& rc);   // POST /api/v1/login, /api/v1/logout
void RegisterHealthRoutes(const RouteContext& rc);  // /healthz, /metrics
void RegisterApiDocRoutes(const RouteContext& rc);  // GET /api/v1/openapi.json
void RegisterOmloxRoutes(const RouteContext& rc);   // the omlox hub API under /v2 (omlox_routes.cc)
// GET /api/v1/accuracy/grid: the predicted-accuracy grid the zones' `predicted` figures are the
// mean of (docs/api-extensions.md).
void RegisterAccuracyRoutes(const RouteContext& rc);
// GET /api/v1/anchors, POST /api/v1/anchors/survey (anchor_routes.h); none when ctx->anchors is
// null.
void RegisterAnchorRoutes(const RouteContext& rc);
// The web page's files at "/" (web_root) and the MIME types they need.
void RegisterStaticRoutes(const RouteContext& rc);

}  // namespace rtls::server
