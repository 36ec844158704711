// The WebSocket port (CONTRACT.md section 4): /ws/live (snapshot, batched fixes, zone events, pings,
// subscribe) and /ws/ingest (each text frame an ingest body, answered with the same JSON as POST).
// Boost.Beast on its own io_context thread(s); Beast's headers stay in ws_server.cc.
//
// A live client that does not read cannot hold up the others: each has a bounded send queue and is
// dropped when it overflows (counted in metrics).
#pragma once

#include <cstddef>
#include <memory>
#include <string>

#include "core/engine.h"
#include "core/types.h"
#include "server/auth.h"
#include "server/ingest.h"
#include "server/metrics.h"
#include "server/pipeline.h"
#include "server/settings.h"

namespace rtls::server {

struct WsServerOptions {
  std::string bind = "0.0.0.0";
  int port = 0;  // 0: a free port (read it back with port())
  WsSettings ws;
  std::size_t max_frame_bytes = 4u << 20;  // larger ingest frames close the connection (1009)
};

class WsServer {
 public:
  // Every pointer must outlive the server.
  WsServer(WsServerOptions options, const Authorizer* auth, const Ingestor* ingestor,
           const Pipeline* pipeline, Metrics* metrics);
  ~WsServer();  // Stop()
  WsServer(const WsServer&) = delete;
  WsServer& operator=(const WsServer&) = delete;

  // Binds and starts the io threads; an error names the address and the reason.
  core::Status Start();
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
