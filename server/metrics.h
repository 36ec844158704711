// Counters for GET /metrics (Prometheus text format). Plain atomics: any thread increments them,
// the /metrics handler reads them; no lock, no ordering between counters (each is exact alone).
#pragma once

#include <atomic>
#include <cstdint>
#include <string>

namespace rtls::server {

struct Metrics {
  std::atomic<std::int64_t> http_requests{0};
  std::atomic<std::int64_t> ingest_bodies{0};       // POST bodies and /ws/ingest frames
  std::atomic<std::int64_t> reports_received{0};    // reports seen in bodies (accepted + rejected)
  std::atomic<std::int64_t> reports_accepted{0};    // queued for the engine (answered 202)
  std::atomic<std::int64_t> reports_rejected{0};    // listed in `rejected`
  std::atomic<std::int64_t> reports_refused_overload{0};  // in bodies answered 503
  std::atomic<std::int64_t> ingest_overloaded{0};   // 503 answers (engine queue or db queue full)
  std::atomic<std::int64_t> ingest_bad_body{0};     // 400 / 413 bodies
  std::atomic<std::int64_t> engine_refused{0};      // accepted by the codec, refused by Engine::Push
  std::atomic<std::int64_t> fixes{0};               // fixes the engine produced
  std::atomic<std::int64_t> zone_events{0};
  std::atomic<std::int64_t> writer_retries{0};      // times the worker waited for room in the db queue
  std::atomic<std::int64_t> ws_clients{0};          // connected /ws/live + /ws/ingest clients
  std::atomic<std::int64_t> ws_connections{0};      // accepted WebSocket connections in total
  std::atomic<std::int64_t> ws_dropped_slow{0};     // live clients dropped for a full send queue
  std::atomic<std::int64_t> ws_messages_sent{0};
  std::atomic<std::int64_t> auth_failures{0};       // 401 and 403 answers
  std::atomic<std::int64_t> sim_reports{0};         // reports fed by --simulate
  std::atomic<std::int64_t> sim_skipped{0};         // simulated reports skipped (engine behind)
};

// Appends one metric in Prometheus text format ("# HELP", "# TYPE", the sample).
void AppendMetric(const char* name, const char* type, const char* help, double value,
                  std::string* out);

}  // namespace rtls::server
