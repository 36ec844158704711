// The WebSocket port (CONTRACT.md section 4): /ws/live (snapshot, batched fixes, zone events,
// proximity events, pings, subscribe) and /ws/ingest (each text frame an ingest body, answered
// with the same JSON as POST); and the omlox socket /v2/ws/socket (omlox_socket.h), here and on
// the HTTP port (Adopt), its messages sent unfragmented. Boost.Beast on its own io_context
// thread(s); Beast's headers stay in ws_server.cc.
//
// A live client that does not read cannot hold up the others: each has a bounded send queue and is
// dropped when it overflows (counted in metrics). /ws/ingest frames are decoded on
// ws.ingest_threads threads of their own, never on the io threads, one frame of a connection at a
// time (the next is read after the answer), at most ws.ingest_queue_bytes waiting (beyond: 503
// overloaded), so an ingest flood does not hold up the live clients' writes.
//
// The front door (issue #19), checked for every path before the path is looked at, so that a path
// added later (omlox /v2/ws/socket) has it too: at most ws.max_connections connections (a new one
// beyond is closed at once) and ws.max_handshakes_per_address of one address still handshaking;
// the handshake within ws.handshake_timeout_s; a browser's Origin must be this server's own host
// or one of cors_origins ("*": any), and Host one of http.allowed_hosts where that is set (403
// otherwise: a web page elsewhere cannot read positions or inject reports through a visitor's
// browser); accept errors (EMFILE) back off instead of spinning. /ws/live messages are at most
// ws.max_live_message_bytes, a subscribe lists at most ws.max_subscribe_tags ids, and a client has
// at most one snapshot waiting to be sent.
#pragma once

#include <cstddef>
#include <memory>
#include <string>
#include <vector>

#include "core/engine.h"
#include "core/types.h"
#include "server/auth.h"
#include "server/ingest.h"
#include "server/metrics.h"
#include "server/pipeline.h"
#include "server/settings.h"

namespace rtls::server {

namespace omlox {
class Hub;
}

struct WsServerOptions {
  std::string bind = "0.0.0.0";
  int port = 0;  // 0: a free port (read it back with port())
  WsSettings ws;
  std::size_t max_frame_bytes = 4u << 20;  // larger ingest frames close the connection (1009)
  std::vector<std::string> cors_origins;   // Origins allowed besides the server's own host
  std::vector<std::string> allowed_hosts;  // Host names answered; empty: any
};

class WsServer {
 public:
  // Every pointer must outlive the server.
  WsServer(WsServerOptions options, const Authorizer* auth, const Ingestor* ingestor,
           const Pipeline* pipeline, Metrics* metrics);
  ~WsServer();  // Stop()
  WsServer(const WsServer&) = delete;
  WsServer& operator=(const WsServer&) = delete;

  // Serves the omlox socket /v2/ws/socket (server/omlox_socket.h) from `hub` (must outlive the
  // server); `omit_subscription_id`: settings omlox.omit_subscription_id. Before Start.
  void SetOmlox(omlox::Hub* hub, bool omit_subscription_id);
  // Binds and starts the io threads; an error names the address and the reason.
  core::Status Start();
  // Takes a connection accepted elsewhere (the HTTP port's /v2/ws/socket, ConnectionOptions::
  // upgrade): `fd` is the socket, `buffered` what was read from it already (at least the request
  // head). The front door's caps apply as to a connection accepted here. Thread safe.
  void Adopt(int fd, std::string buffered);
  // Closes every connection and joins the threads. Idempotent.
  void Stop();
  int port() const;

  // Queues the engine's output for the live clients (sent at the next batch tick). Thread safe and
  // cheap: called on the pipeline worker.
  void Publish(const core::EngineOutput& output);
  // One more message (JSON text) for every /ws/live client with the next batch, whatever it
  // subscribed to (the anchors' state events).
  void PublishMessage(std::string message);

  // The implementation (ws_server.cc); public only so that its session class can name it.
  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace rtls::server
