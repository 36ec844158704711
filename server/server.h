// The whole server as one object (CONTRACT.md section 0): settings, site, track store and writer,
// the engine pipeline, REST and WebSocket ports, and the optional simulator feed. main.cc and the
// integration tests both use it. Start/Stop from one thread; the accessors from any.
#pragma once

#include <memory>
#include <optional>
#include <string>

#include "core/site.h"
#include "core/types.h"
#include "server/bus_node.h"
#include "server/metrics.h"
#include "server/settings.h"

namespace rtls::server {

struct ServerOptions {
  std::string site_path;             // --site (required unless `site` is given)
  std::optional<core::Site> site;    // tests: the site itself, instead of a file
  std::string db_path = "rtls.db";   // --db
  int http_port = 8080;              // --port; 0: a free port
  std::optional<int> ws_port;        // --ws-port; default http_port + 1 (0 when http_port is 0)
  std::string config_path;           // --config; "" = built-in defaults (or `settings`)
  std::optional<Settings> settings;  // tests: settings themselves, instead of a file
  bool simulate = false;             // --simulate
  bool quiet = false;                // no start-up banner on stdout
  std::string bus_uri;               // --bus nats://...; "" = one process, no bus (v1)
  Role role = Role::kAll;            // --role (needs --bus unless `all`)
};

class Server {
 public:
  Server();
  ~Server();  // Stop()
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  // Loads everything and starts serving. An error names the file, the JSON path or the port and
  // the reason; nothing is left running after an error.
  core::Status Start(const ServerOptions& options);
  // Stops taking requests, processes every accepted report, commits every fix. Idempotent.
  void Stop();

  int http_port() const;
  int ws_port() const;
  const Settings& settings() const;
  Metrics& metrics();
  // Blocks until every report accepted so far has been through the engine and its fixes are
  // committed to the store, or `timeout_ms` passes; true when done. For tests and checkpoints.
  bool WaitIdle(int timeout_ms);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The folder the web page is served from when the settings name none: web/ next to the binary,
// ../share/rtls/web beside it (an installed tree), else the source tree's web/ (compiled in).
std::string DefaultWebRoot();

}  // namespace rtls::server
