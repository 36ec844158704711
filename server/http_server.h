// The REST side (CONTRACT.md sections 2, 3, 5, 6) on cpp-httplib: every read, POST /api/v1/reports,
// /healthz, /metrics, and the web page's static files at "/". httplib's header stays in
// http_server.cc. Every 4xx/5xx answer is {"error","code"} JSON; a handler that throws answers 500
// (or 503 for a storage error) instead of ending the process.
#pragma once

#include <functional>
#include <memory>
#include <string>
#include <string_view>

#include "core/site.h"
#include "core/types.h"
#include "db/track_store.h"
#include "db/track_writer.h"
#include "server/auth.h"
#include "server/ingest.h"
#include "server/metrics.h"
#include "server/pipeline.h"
#include "server/settings.h"

namespace rtls::server {

class AnchorService;
class BusNode;
namespace omlox {
class Hub;
}

// What replacing the running site came to (HttpContext::replace_site): 200, or the status, message
// and code of the error (nothing changed then, unless `status` is 503: saved, applied later).
struct SiteChangeResult {
  int status = 200;
  std::string error;
  std::string code;
  bool persisted = false;  // the site file was replaced
};

// What the handlers use; every pointer must outlive the HTTP server. `store`/`writer` may be null
// (no storage: track and export answer 503).
struct HttpContext {
  const Settings* settings = nullptr;
  Pipeline* pipeline = nullptr;
  const Ingestor* ingestor = nullptr;
  const Authorizer* auth = nullptr;
  Metrics* metrics = nullptr;
  db::TrackStore* store = nullptr;
  db::TrackWriter* writer = nullptr;
  omlox::Hub* omlox = nullptr;       // the omlox hub API under /v2; null: not served
  std::function<int()> ws_port;      // the WebSocket port, for GET /api/v1/config
  std::string web_root;              // static files at "/"; "" or missing folder: none
  AnchorService* anchors = nullptr;  // /api/v1/anchors routes and metrics; null: none
  // Takes the connections of GET /v2/ws/socket (the omlox socket on this port: WsServer::Adopt);
  // null: that path is an ordinary route (404).
  std::function<void(int fd, std::string buffered)> omlox_socket;
  const BusNode* bus = nullptr;  // --bus: the node's role and what it lost, on /healthz
  // PUT /api/v1/site: replaces the running site with `site` (validated), `text` its file's text.
  // Null: the site cannot be replaced (405).
  std::function<SiteChangeResult(core::Site site, std::string_view text)> replace_site;
};

class HttpServer {
 public:
  HttpServer(HttpContext context, std::string bind, int port);
  ~HttpServer();  // Stop()
  HttpServer(const HttpServer&) = delete;
  HttpServer& operator=(const HttpServer&) = delete;

  // Binds (port 0: a free one) and starts serving on its own thread.
  core::Status Start();
  // Stops accepting, finishes the requests in flight, joins. Idempotent.
  void Stop();
  int port() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rtls::server
