// Counters for GET /metrics (Prometheus text format). Plain atomics: any thread increments them,
// the /metrics handler reads them; no lock, no ordering between counters (each is exact alone).
#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <string>

namespace rtls::server {

// A Prometheus histogram of durations in seconds with fixed buckets (1 ms .. 10 s, about x2.5 a
// step), lock-free: Observe() from any thread is two relaxed atomic adds and a CAS loop for the
// sum.
class DurationHistogram {
 public:
  static constexpr std::array<double, 12> kBounds = {0.001, 0.0025, 0.005, 0.01, 0.025, 0.05,
                                                     0.1,   0.25,   0.5,   1.0,  2.5,   10.0};
  void Observe(double seconds);
  // Appends "# HELP", "# TYPE name histogram", the cumulative _bucket{le=...} lines, _sum, _count.
  void Append(const char* name, const char* help, std::string* out) const;

 private:
  std::array<std::atomic<std::int64_t>, kBounds.size() + 1> buckets_{};  // last: above 10 s
  std::atomic<double> sum_{0.0};
};

struct Metrics {
  std::atomic<std::int64_t> http_requests{0};
  std::atomic<std::int64_t> ingest_bodies{0};     // POST bodies and /ws/ingest frames
  std::atomic<std::int64_t> reports_received{0};  // reports seen in bodies (accepted + rejected)
  std::atomic<std::int64_t> reports_accepted{0};  // queued for the engine (answered 202)
  std::atomic<std::int64_t> reports_rejected{0};  // listed in `rejected`
  std::atomic<std::int64_t> reports_refused_overload{0};  // in bodies answered 503
  std::atomic<std::int64_t> ingest_overloaded{0};  // 503 answers (engine queue or db queue full)
  std::atomic<std::int64_t> ingest_bad_body{0};    // 400 / 413 bodies
  std::atomic<std::int64_t> engine_refused{0};     // accepted by the codec, refused by Engine::Push
  std::atomic<std::int64_t> fixes{0};              // fixes the engine produced
  std::atomic<std::int64_t> zone_events{0};
  std::atomic<std::int64_t> proximity_starts{0};       // AGV-person pairs that came close
  std::atomic<std::int64_t> proximity_ends{0};         // ... and were released
  std::atomic<std::int64_t> omlox_published{0};        // Locations published on /v2/ws/socket
  std::atomic<std::int64_t> omlox_publish_refused{0};  // published payloads refused
  std::atomic<std::int64_t> writer_retries{0};   // times the worker waited for room in the db queue
  std::atomic<std::int64_t> ws_clients{0};       // connected /ws/live + /ws/ingest clients
  std::atomic<std::int64_t> ws_connections{0};   // accepted WebSocket connections in total
  std::atomic<std::int64_t> ws_dropped_slow{0};  // live clients dropped for a full send queue
  std::atomic<std::int64_t> ws_messages_sent{0};
  std::atomic<std::int64_t> auth_failures{0};  // 401 and 403 answers
  std::atomic<std::int64_t> sim_reports{0};    // reports fed by --simulate
  std::atomic<std::int64_t> sim_skipped{0};    // simulated reports skipped (engine behind)
  DurationHistogram report_to_fix;  // receive -> the engine's fixes handed on, per ingest batch
  DurationHistogram http_request;   // a worker's time on one request (handler and answer)
  DurationHistogram db_write;       // one committed store transaction of the writer
};

// Appends one metric in Prometheus text format ("# HELP", "# TYPE", the sample).
void AppendMetric(const char* name, const char* type, const char* help, double value,
                  std::string* out);

}  // namespace rtls::server
