#include "server/http_server.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <exception>
#include <optional>
#include <thread>
#include <utility>

#include "db/error.h"
#include "server/anchor_routes.h"
#include "server/http_connections.h"
#include "server/httplib_include.h"
#include "server/omlox_wire.h"
#include "server/routes.h"
#include "server/wire.h"

namespace rtls::server {
namespace {

// Static files: a decoded NUL would let a suffix after it pick the content type
// (/README.md%00.html as text/html); dot segments (.git, .env) are never served; of
// web/node_modules only what the page loads (<package>/dist/).
std::optional<int> StaticPathRefusal(const std::string& path) {
  if (path.find('\0') != std::string::npos) return 400;
  if (path.find("/.") != std::string::npos) return 404;
  if (path.rfind("/node_modules/", 0) == 0) {
    const std::size_t pkg_end = path.find('/', 14);
    if (pkg_end == std::string::npos || path.compare(pkg_end, 6, "/dist/") != 0) return 404;
  }
  return std::nullopt;
}

// The omlox hub API answers its errors in its own Error shape.
bool IsOmloxPath(const std::string& path) { return path.rfind("/v2/", 0) == 0 || path == "/v2"; }

std::string AuthErrorMessage(AuthResult auth) {
  switch (auth) {
    case AuthResult::kMissing:
      return "Authorization: a Bearer token is required";
    case AuthResult::kInvalid:
      return "Authorization: the token is not valid";
    default:
      return "Authorization: the token does not grant this access";
  }
}

const char* StatusCode(int status) {
  switch (status) {
    case 400:
      return "bad_request";
    case 401:
      return "unauthorized";
    case 403:
      return "forbidden";
    case 404:
      return "not_found";
    case 405:
      return "method_not_allowed";
    case 413:
      return "too_large";
    case 414:
      return "uri_too_long";
    case 416:
      return "range_not_satisfiable";
    case 503:
      return "unavailable";
    default:
      return status >= 500 ? "internal" : "error";
  }
}

}  // namespace

struct HttpServer::Impl {
  Impl(HttpContext c, std::string b, int p)
      : ctx(std::move(c)), bind(std::move(b)), requested_port(p) {}

  static ConnectionOptions Connections(const HttpContext& ctx) {
    const Settings& settings = *ctx.settings;
    Metrics* metrics = ctx.metrics;
    const HttpSettings& http = settings.http;
    ConnectionOptions o;
    if (ctx.omlox_socket) {
      o.upgrade_path = "/v2/ws/socket";
      o.upgrade = ctx.omlox_socket;
    }
    if (metrics != nullptr) {
      o.on_request_seconds = [metrics](double v) { metrics->http_request.Observe(v); };
    }
    o.front_door.max_body_bytes = settings.limits.max_body_bytes;
    o.threads = static_cast<std::size_t>(http.threads);
    o.max_threads = static_cast<std::size_t>(std::max(http.threads, http.max_threads));
    o.max_connections = static_cast<std::size_t>(http.max_connections);
    o.front_door.max_head_bytes = http.max_head_bytes;
    o.front_door.max_header_lines = http.max_header_lines;
    o.front_door.allowed_hosts = http.allowed_hosts;
    o.min_body_rate = http.min_body_rate_bytes_s;
    o.max_pending_body_bytes = http.max_pending_body_bytes;
    o.listen_backlog = http.listen_backlog;
    return o;
  }

  HttpContext ctx;
  const std::string bind;
  const int requested_port;
  // Idle keep-alive connections and slow heads hold no worker: see http_connections.h.
  ConnectionServer svr{Connections(ctx)};
  std::thread thread;
  std::atomic<bool> listen_returned{false};  // set by `thread` when listen_after_bind returns
  int port = 0;
  bool started = false;

  // Which token a request needs; nullopt: open (static files, /healthz, CORS preflight).
  static std::optional<Access> AccessFor(const httplib::Request& req) {
    if (req.method == "OPTIONS") return std::nullopt;
    // The login checks the token of its body itself; the logout only clears a cookie.
    if (req.path == "/api/v1/login" || req.path == "/api/v1/logout") return std::nullopt;
    if (req.path == "/api/v1/reports") return Access::kIngest;
    // A candidate site's predicted accuracy changes nothing: a read.
    if (req.path == "/api/v1/accuracy/grid") return Access::kRead;
    if (req.path.rfind("/v2/", 0) == 0) {
      // omlox: providers pushing locations need the ingest token, reads the read token, the rest
      // (creating, changing, deleting) the admin token.
      if (req.method == "PUT" && req.path.size() > 9 &&
          (req.path.compare(req.path.size() - 9, 9, "/location") == 0 ||
           req.path == "/v2/providers/locations")) {
        return Access::kIngest;
      }
      return req.method == "GET" || req.method == "HEAD" ? Access::kRead : Access::kAdmin;
    }
    if (req.path.rfind("/api/", 0) == 0 || req.path == "/metrics") {
      return req.method == "GET" || req.method == "HEAD" ? Access::kRead : Access::kAdmin;
    }
    return std::nullopt;
  }

  std::string CorsOrigin(const httplib::Request& req) const {
    if (ctx.settings->cors_origins.empty()) return {};
    const std::string origin = req.get_header_value("Origin");
    for (const std::string& allowed : ctx.settings->cors_origins) {
      if (allowed == "*") return "*";
      if (!origin.empty() && allowed == origin) return origin;
    }
    return {};
  }

  void Routes() {
    svr.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
      ctx.metrics->http_requests.fetch_add(1, std::memory_order_relaxed);
      const std::string origin = CorsOrigin(req);
      // CORS only where cors_origins names the request's Origin (or "*"): no Access-Control-*
      // header otherwise. No Allow-Credentials: the login cookie (SameSite=Strict) is for the
      // page of this server, never for another origin's scripts.
      if (!origin.empty()) {
        res.set_header("Access-Control-Allow-Origin", origin);
        res.set_header("Access-Control-Expose-Headers", "Retry-After, Content-Disposition");
        res.set_header("Vary", "Origin");
      }
      if (const std::optional<int> refused = StaticPathRefusal(req.path)) {
        SendError(res, *refused, "path: not served", StatusCode(*refused));
        return httplib::Server::HandlerResponse::Handled;
      }
      const std::optional<Access> access = AccessFor(req);
      if (!access) return httplib::Server::HandlerResponse::Unhandled;
      const std::string header = req.get_header_value("Authorization");
      std::string token(BearerToken(header));
      // The page's login cookie stands in for the read token, for reads only.
      if (token.empty() && *access == Access::kRead)
        token = CookieToken(req.get_header_value("Cookie"));
      const AuthResult auth = ctx.auth->Check(*access, token);
      if (auth == AuthResult::kOk) return httplib::Server::HandlerResponse::Unhandled;
      ctx.metrics->auth_failures.fetch_add(1, std::memory_order_relaxed);
      if (AuthStatus(auth) == 401) res.set_header("WWW-Authenticate", "Bearer");
      if (IsOmloxPath(req.path)) {
        SendJson(res, AuthStatus(auth),
                 omlox::ErrorJson({AuthStatus(auth), AuthErrorMessage(auth)}));
      } else {
        SendJson(res, AuthStatus(auth), AuthErrorJson(auth));
      }
      return httplib::Server::HandlerResponse::Handled;
    });

    svr.Options(R"(.*)", [this](const httplib::Request& req, httplib::Response& res) {
      if (!CorsOrigin(req).empty()) {
        res.set_header("Access-Control-Allow-Methods", "GET, HEAD, POST, OPTIONS");
        res.set_header("Access-Control-Allow-Headers", "Authorization, Content-Type");
        res.set_header("Access-Control-Max-Age", "600");
      }
      res.status = 204;
    });

    RouteContext rc;
    rc.svr = &svr;
    rc.ctx = &ctx;
    rc.connections = &svr;
    rc.http_port = [this] { return port; };
    RegisterReportRoutes(rc);
    RegisterSiteRoutes(rc);
    RegisterTagRoutes(rc);
    RegisterZoneRoutes(rc);
    RegisterExportRoutes(rc);
    RegisterConfigRoutes(rc);
    RegisterLoginRoutes(rc);
    RegisterHealthRoutes(rc);
    RegisterAccuracyRoutes(rc);
    RegisterAnchorRoutes(rc);
    RegisterApiDocRoutes(rc);
    RegisterOmloxRoutes(rc);
    RegisterStaticRoutes(rc);

    svr.set_error_handler(httplib::Server::HandlerWithResponse(
        [](const httplib::Request& req, httplib::Response& res) {
          // Called for every status >= 400; only fill in answers that have no body of their own.
          if (!res.body.empty()) return httplib::Server::HandlerResponse::Unhandled;
          std::string message;
          if (res.status == 404) {
            message = "path: " + req.path + " not found";
          } else if (res.status == 413) {
            message = "body: larger than the limit (limits.max_body_bytes)";
          } else {
            message = "request: failed with HTTP status " + std::to_string(res.status);
          }
          if (IsOmloxPath(req.path)) {
            res.set_content(omlox::ErrorJson({res.status, message}), "application/json");
          } else {
            res.set_content(ErrorJson(message, StatusCode(res.status)), "application/json");
          }
          return httplib::Server::HandlerResponse::Handled;
        }));

    svr.set_exception_handler(
        [](const httplib::Request& req, httplib::Response& res, std::exception_ptr ep) {
          int status = 500;
          std::string code = "internal";
          std::string what = "unknown error";
          try {
            std::rethrow_exception(ep);
          } catch (const db::DbError& e) {
            status = 503;
            code = "storage";
            what = e.what();
          } catch (const std::exception& e) {
            what = e.what();
          } catch (...) {
          }
          std::fprintf(stderr, "rtls-server: %s %s failed: %s\n", req.method.c_str(),
                       req.path.c_str(), what.c_str());
          res.status = status;
          if (IsOmloxPath(req.path)) {
            res.set_content(omlox::ErrorJson({status, req.path + ": " + what}), "application/json");
          } else {
            res.set_content(ErrorJson(req.path + ": " + what, code), "application/json");
          }
        });
  }
};

HttpServer::HttpServer(HttpContext context, std::string bind, int port)
    : impl_(std::make_unique<Impl>(std::move(context), std::move(bind), port)) {}

HttpServer::~HttpServer() { Stop(); }

core::Status HttpServer::Start() {
  Impl& s = *impl_;
  const Settings& settings = *s.ctx.settings;
  // Every tunable at run time: Debian's compiled httplib ignores the CPPHTTPLIB_* macros. The
  // worker pool and the connection limits come from the settings through ConnectionServer.
  s.svr.set_tcp_nodelay(true);  // without it each small answer waits ~40 ms for Nagle
  s.svr.set_keep_alive_timeout(settings.http.keep_alive_timeout_s);
  s.svr.set_keep_alive_max_count(static_cast<std::size_t>(settings.http.keep_alive_max_count));
  s.svr.set_read_timeout(settings.http.read_timeout_s, 0);
  s.svr.set_write_timeout(settings.http.write_timeout_s, 0);
  s.svr.set_payload_max_length(settings.limits.max_body_bytes);
  s.Routes();
  if (s.requested_port == 0) {
    s.port = s.svr.bind_to_any_port(s.bind);
  } else if (s.svr.bind_to_port(s.bind, s.requested_port)) {
    s.port = s.requested_port;
  } else {
    s.port = -1;
  }
  if (s.port <= 0) {
    return core::Status::Error("http: cannot listen on " + s.bind + ":" +
                               std::to_string(s.requested_port) + " (in use or not permitted)");
  }
  s.svr.ApplyListenBacklog();
  s.started = true;
  s.listen_returned = false;
  s.thread = std::thread([&s] {
    s.svr.listen_after_bind();
    s.listen_returned = true;
  });
  return core::Status::Ok();
}

void HttpServer::Stop() {
  Impl& s = *impl_;
  if (!s.started) return;
  s.started = false;
  // httplib's stop() does nothing until the listen loop has started (is_running): a Stop soon
  // after Start would leave that thread in accept() for ever. Wait for the loop (microseconds).
  while (!s.svr.is_running() && !s.listen_returned) {
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  s.svr.stop();
  if (s.thread.joinable()) s.thread.join();
}

int HttpServer::port() const { return impl_->port; }

}  // namespace rtls::server
