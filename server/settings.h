// Server settings (`--config FILE`, CONTRACT.md section 0): tokens, flush interval, queue
// capacities, engine and solver options, retention, HTTP/WebSocket tuning, limits. Every key is
// documented in config/server.md; config/server.json lists them all with their defaults. Unknown
// keys are refused with the key named (a typo must not silently fall back to a default); keys that
// start with "_" are comments and ignored.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "core/anchor_health.h"
#include "core/engine.h"
#include "core/types.h"
#include "db/track_writer.h"
#include "server/codec.h"
#include "server/pipeline.h"

namespace rtls::server {

struct Tokens {
  std::string ingest;  // POST /api/v1/reports, /ws/ingest; "" = open
  std::string read;    // every GET of /api/v1 and /metrics, /ws/live; "" = open
  std::string admin;   // changes (site, anchors); also accepted wherever read or ingest is
};

struct HttpSettings {
  int threads = 16;                // worker threads kept ready; a connection holds one only
                                   // while a request is processed (http_connections.h)
  int max_threads = 64;            // workers at most while all are busy (at least `threads`)
  int max_connections = 512;       // beyond: the longest-idle connection is closed, else 503
  int keep_alive_timeout_s = 2;    // idle keep-alive connections are closed after this
  int keep_alive_max_count = 100;  // requests per connection before it is closed
  int read_timeout_s = 5;          // slow clients (slowloris) are cut after this
  int write_timeout_s = 5;
  std::string bind = "0.0.0.0";  // address both ports listen on
  // The front door (front_door.h): checked on every request head before httplib reads it.
  std::size_t max_head_bytes = 64 * 1024;           // request line and headers; more is 431
  std::size_t max_header_lines = 100;               // more is 431
  std::size_t min_body_rate_bytes_s = 16384;        // after read_timeout_s; slower bodies are 408
  std::size_t max_pending_body_bytes = 256u << 20;  // bodies being received, in all; then 503
  int listen_backlog = 1024;
  int max_exports = 8;  // GET /api/v1/export answers being sent at a time; more: 503
  // Host names (no port) both ports answer to; empty: any. Set against DNS rebinding.
  std::vector<std::string> allowed_hosts;
};

struct WsSettings {
  int threads = 1;  // io_context threads
  // Per client: a client whose unsent messages exceed either bound is dropped (a slow reader).
  std::size_t send_queue_messages = 4096;  // zone events are one message each
  std::size_t send_queue_bytes = 8u << 20;
  int batch_ms = 25;  // live fixes wait at most this long for their batch
  int ping_interval_s = 30;
  // The WebSocket front door (ws_server.h).
  int max_connections = 256;  // open WebSocket connections (handshaking or not); more closed
  int max_handshakes_per_address = 64;  // connections of one address still in their handshake
  int handshake_timeout_s = 3;          // a handshake not complete by then is closed
  std::size_t max_live_message_bytes = 65536;  // /ws/live client messages (subscribe)
  std::size_t max_subscribe_tags = 1024;       // ids in one subscribe
  // /ws/ingest frames are decoded on threads of their own, not the io threads (ws_server.h).
  int ingest_threads = 2;
  std::size_t ingest_queue_bytes = 64u << 20;  // frames waiting for them; beyond: 503 overloaded
};

// The ingest limits with the server's defaults: a report more than 5 minutes ahead of the
// server's clock is refused (a gateway clock in 2100 or "t": 1e308 would otherwise move the
// latest time, and with it every zone's live window, for good).
inline IngestLimits ServerIngestLimits() {
  IngestLimits limits;
  limits.max_future_s = 300.0;
  return limits;
}

struct SimulateSettings {
  double rate_hz = 10.0;           // reports per second of each moving tag under --simulate
  double item_rate_hz = 1.0;       // items (they stand still most of the time)
  double reference_rate_hz = 2.0;  // reference tags
  std::uint64_t seed = 1;
  // The simulator skips (and counts) its reports while the engine queue is deeper than this, so a
  // slow machine shows a live map instead of a growing backlog.
  std::size_t max_queue_depth = 5000;
};

// Anchors: health states and their webhook, the self-survey (docs/anchors.md).
struct AnchorSettings {
  core::AnchorHealthOptions health;  // silent / suspect thresholds and windows
  double evaluate_interval_s = 1.0;  // how often health is evaluated (events on /ws/live)
  std::string webhook_url;           // "" = none; else http://host[:port]/path, POSTed each event
  int webhook_timeout_ms = 2000;     // per attempt
  int webhook_retries = 3;           // attempts after the first, 1 s, 2 s, 4 s apart
  std::size_t webhook_queue = 1000;  // events waiting for the webhook; older ones are dropped
  double survey_range_sigma = 0.05;  // m, one anchor-to-anchor range's noise
  double survey_height_prior_sigma = 0.0;  // m; > 0 keeps z near the site's (one mounting height)
  double survey_gate_m = 1.0;              // samples this far from their pair's median are dropped
};

// The omlox hub API (/v2, docs/omlox.md).
struct OmloxSettings {
  // Clients that route every message by subscription id 0 (omlox-client-go, OMLOX.md section 8
  // rule 1): leave subscription_id out of "message" events, and answer no error to a bad published
  // payload (rule 2: such a client blocks on an error it did not ask for); it is counted instead.
  bool omit_subscription_id = false;
};

// --bus (server/bus_node.h, docs/cluster.md).
struct BusSettings {
  int shards = 8;              // report subjects per site; fixed for a site's lifetime
  int replicas = 1;            // JetStream replicas of the report stream (3 on a 3-node cluster)
  double ack_wait_s = 30.0;    // a report message not acked (its fixes committed) by then: again
  double max_age_s = 86400.0;  // report messages are kept this long at most
  int fetch_batch = 256;       // messages an engine takes from a shard at once
  // s: an engine's lease on a shard (JetStream KV) lasts this long unless renewed (every third of
  // it); a dead engine's shards are taken over about this long after its last renewal.
  double lease_ttl_s = 3.0;
};

struct Settings {
  Tokens tokens;
  // Each default is the component's own (one place): the settings file only overrides it.
  int flush_interval_ms =  // db commit interval (CONTRACT.md section 7)
      static_cast<int>(db::TrackWriterOptions{}.flush_interval.count());
  std::size_t batch_rows = db::TrackWriterOptions{}.batch_rows;  // db rows per transaction at most
  // Measurements waiting for the engine, fix rows waiting for the db; then 503.
  std::size_t engine_queue_capacity = PipelineOptions{}.queue_capacity;
  std::size_t writer_queue_capacity = db::TrackWriterOptions{}.queue_capacity;
  int tick_interval_ms = 20;    // engine Tick period (closes TWR epochs)
  core::EngineOptions engine;   // twr formula, twr window, solver, tracking, margins
  double retention_days = 0.0;  // 0 keeps everything
  bool store_raw_reports = false;
  int chunk_fixes = 32;           // db::SqliteOptions: fixes a stored chunk holds
  double chunk_max_age_s = 10.0;  // ... and how long a chunk stays open at most
  int checkpoint_pages = 1000;    // db::SqliteOptions: WAL pages that start a checkpoint
  HttpSettings http;
  WsSettings ws;
  IngestLimits limits = ServerIngestLimits();
  std::vector<std::string> cors_origins;  // empty: no CORS headers; "*" allows any origin
  std::string web_root;                   // "" = the built-in default (see server.h)
  SimulateSettings simulate;
  AnchorSettings anchors;
  OmloxSettings omlox;
  BusSettings bus;  // --bus only (docs/cluster.md)
};

// Parses the settings file's text; on error `settings` is unchanged and the message names the key
// ("settings: solver.loss: expected one of none, huber, cauchy").
core::Status ParseSettings(std::string_view json_text, Settings* settings);
// Reads and parses `path`; the message also names the file.
core::Status LoadSettingsFile(const std::string& path, Settings* settings);

// The solver options as the settings file writes them (for GET /api/v1/config).
std::string SolverOptionsJson(const core::SolverOptions& solver);

}  // namespace rtls::server
