// GET /healthz (open) and GET /metrics (Prometheus text, CONTRACT.md section 6).
#include <chrono>
#include <string>

#include "server/anchor_routes.h"
#include "server/bus_node.h"
#include "server/routes.h"
#include "server/wire.h"

namespace rtls::server {
namespace {

std::string ConnectionMetricsText(const ConnectionServer& svr) {
  const ConnectionStats c = svr.stats();
  std::string out;
  auto gauge = [&out](const char* name, const char* help, std::size_t v) {
    AppendMetric(name, "gauge", help, static_cast<double>(v), &out);
  };
  auto counter = [&out](const char* name, const char* help, std::int64_t v) {
    AppendMetric(name, "counter", help, static_cast<double>(v), &out);
  };
  gauge("rtls_http_connections_open", "Open HTTP connections.", c.open);
  gauge("rtls_http_connections_parked", "HTTP connections idle or sending their head (no thread).",
        c.parked);
  gauge("rtls_http_threads", "HTTP worker threads alive.", c.threads);
  gauge("rtls_http_threads_busy", "HTTP worker threads processing a request.", c.busy);
  counter("rtls_http_connections_total", "HTTP connections accepted.", c.accepted);
  counter("rtls_http_connections_refused_total", "HTTP connections answered 503 (max_connections).",
          c.refused);
  counter("rtls_http_connections_evicted_total", "Idle HTTP connections closed for a new one.",
          c.evicted);
  counter("rtls_http_read_timeouts_total", "HTTP connections cut for read_timeout_s.", c.timed_out);
  counter("rtls_http_idle_closed_total",
          "Keep-alive connections closed after keep_alive_timeout_s.", c.idle_closed);
  counter("rtls_http_front_door_refused_total",
          "Requests refused before parsing (framing, size, encoding, media type, Host).",
          c.front_door_refused);
  counter("rtls_http_body_timeouts_total", "Bodies slower than min_body_rate_bytes_s (408).",
          c.body_timeouts);
  gauge("rtls_http_pending_body_bytes", "Announced bytes of the bodies being received.",
        c.pending_body_bytes);
  return out;
}

std::string MetricsText(const HttpContext& ctx) {
  const Metrics& m = *ctx.metrics;
  std::string out;
  auto counter = [&out](const char* name, const char* help, const std::atomic<std::int64_t>& v) {
    AppendMetric(name, "counter", help, static_cast<double>(v.load(std::memory_order_relaxed)),
                 &out);
  };
  auto gauge = [&out](const char* name, const char* help, double v) {
    AppendMetric(name, "gauge", help, v, &out);
  };
  counter("rtls_http_requests_total", "HTTP requests received.", m.http_requests);
  counter("rtls_ingest_bodies_total", "Ingest bodies (POST bodies and /ws/ingest frames).",
          m.ingest_bodies);
  counter("rtls_reports_received_total", "Reports in decoded ingest bodies.", m.reports_received);
  counter("rtls_reports_accepted_total", "Reports queued for the engine.", m.reports_accepted);
  counter("rtls_reports_rejected_total", "Reports rejected by validation.", m.reports_rejected);
  counter("rtls_reports_overload_total", "Reports in bodies refused with 503.",
          m.reports_refused_overload);
  counter("rtls_ingest_503_total", "Ingest answers 503 (engine or db queue full or behind).",
          m.ingest_overloaded);
  counter("rtls_ingest_bad_body_total", "Ingest bodies answered 400 or 413.", m.ingest_bad_body);
  counter("rtls_engine_refused_total", "Measurements the engine refused after decoding.",
          m.engine_refused);
  counter("rtls_fixes_total", "Fixes produced by the engine.", m.fixes);
  counter("rtls_zone_events_total", "Zone enter/exit events.", m.zone_events);
  counter("rtls_proximity_starts_total",
          "AGV-person pairs closer than proximity.distance_m (proximity events started).",
          m.proximity_starts);
  counter("rtls_proximity_ends_total", "Proximity events ended (apart, or a tag silent).",
          m.proximity_ends);
  counter("rtls_omlox_published_total", "Locations published by clients on /v2/ws/socket.",
          m.omlox_published);
  counter("rtls_omlox_publish_refused_total",
          "Payloads published on /v2/ws/socket and refused (invalid, or the engine busy).",
          m.omlox_publish_refused);
  counter("rtls_writer_waits_total", "Times the engine worker waited for room in the db queue.",
          m.writer_retries);
  counter("rtls_auth_failures_total", "Answers 401 or 403.", m.auth_failures);
  counter("rtls_ws_connections_total", "WebSocket connections accepted.", m.ws_connections);
  counter("rtls_ws_dropped_slow_total", "Live clients dropped for a full send queue.",
          m.ws_dropped_slow);
  counter("rtls_ws_messages_sent_total", "WebSocket messages sent.", m.ws_messages_sent);
  counter("rtls_sim_reports_total", "Reports fed by the simulator.", m.sim_reports);
  counter("rtls_sim_skipped_total", "Simulated reports skipped while the engine was behind.",
          m.sim_skipped);
  m.report_to_fix.Append("rtls_report_to_fix_seconds",
                         "Receive to the engine's fixes handed to the live feed and the writer, "
                         "per ingest batch, s.",
                         &out);
  m.http_request.Append("rtls_http_request_duration_seconds",
                        "A worker's time on one HTTP request (handler and answer; the body was "
                        "received before), s.",
                        &out);
  m.db_write.Append("rtls_db_write_duration_seconds", "One committed store transaction, s.", &out);
  gauge("rtls_ws_clients", "Connected WebSocket clients.",
        static_cast<double>(m.ws_clients.load(std::memory_order_relaxed)));
  gauge("rtls_engine_queue_depth", "Measurements waiting for the engine.",
        static_cast<double>(ctx.pipeline->queue_depth()));
  gauge("rtls_engine_queue_capacity", "Capacity of the engine queue.",
        static_cast<double>(ctx.pipeline->queue_capacity()));
  gauge("rtls_engine_queue_age_seconds",
        "Age (by receive time) of the oldest report the engine has not handed on, s.",
        ctx.pipeline->queue_age_seconds());
  gauge("rtls_engine_queue_max_age_seconds",
        "Ingest answers 503 while the engine queue is older than this (0: no limit), s.",
        std::chrono::duration<double>(ctx.pipeline->max_queue_age()).count());
  if (ctx.ingestor != nullptr) {
    const Ingestor& in = *ctx.ingestor;
    AppendMetric("rtls_ingest_503_engine_full_total", "counter",
                 "Ingest answers 503: no room in the engine queue.",
                 static_cast<double>(in.refused(SubmitResult::kQueueFull)), &out);
    AppendMetric("rtls_ingest_503_engine_late_total", "counter",
                 "Ingest answers 503: the engine queue older than its max age.",
                 static_cast<double>(in.refused(SubmitResult::kQueueLate)), &out);
    AppendMetric("rtls_ingest_503_store_total", "counter",
                 "Ingest answers 503: the db queue full, behind its flush interval, or failing.",
                 static_cast<double>(in.refused(SubmitResult::kStoreFull)), &out);
  }
  if (ctx.writer != nullptr) {
    const db::TrackWriterStats s = ctx.writer->stats();
    const db::StoreHealth h = ctx.writer->health();
    AppendMetric("rtls_db_rows_written_total", "counter", "Rows committed to the store.",
                 static_cast<double>(s.rows_written), &out);
    AppendMetric("rtls_db_fixes_written_total", "counter", "Fixes committed to the store.",
                 static_cast<double>(s.fixes_written), &out);
    AppendMetric("rtls_db_batches_total", "counter", "Committed write transactions.",
                 static_cast<double>(s.batches), &out);
    AppendMetric("rtls_db_write_errors_total", "counter", "Failed write attempts (retried).",
                 static_cast<double>(s.errors), &out);
    AppendMetric("rtls_db_rows_refused_total", "counter", "Rows refused for a full db queue.",
                 static_cast<double>(s.rows_refused), &out);
    AppendMetric("rtls_db_rows_dropped_total", "counter", "Rows given up at stop.",
                 static_cast<double>(s.rows_dropped), &out);
    AppendMetric("rtls_db_retention_deleted_total", "counter", "Rows deleted by retention.",
                 static_cast<double>(s.retention_deleted), &out);
    gauge("rtls_db_queue_rows", "Rows accepted and not yet committed.",
          static_cast<double>(s.queue_rows));
    gauge("rtls_db_queue_capacity", "Capacity of the db queue.",
          static_cast<double>(s.queue_capacity));
    gauge("rtls_db_queue_age_seconds",
          "Age (by receive time) of the oldest row not yet committed, s.",
          s.oldest_row_age_ms / 1000.0);
    gauge("rtls_db_write_latency_last_ms", "Latency of the last batch write, ms.", s.last_write_ms);
    gauge("rtls_db_write_latency_avg_ms", "Mean batch write latency, ms.", s.avg_write_ms);
    gauge("rtls_db_write_latency_max_ms", "Max batch write latency, ms.", s.max_write_ms);
    gauge("rtls_db_healthy", "1 when the store works.", h.ok ? 1.0 : 0.0);
  }
  if (ctx.store != nullptr) {
    const db::StoreStats st = ctx.store->Stats();
    AppendMetric("rtls_db_checkpoints_total", "counter",
                 "WAL checkpoint rounds (off the writer's thread).",
                 static_cast<double>(st.checkpoints), &out);
    AppendMetric("rtls_db_checkpoint_errors_total", "counter", "WAL checkpoint rounds that failed.",
                 static_cast<double>(st.checkpoint_errors), &out);
    gauge("rtls_db_checkpoint_last_ms", "Duration of the last WAL checkpoint, ms.",
          st.checkpoint_last_ms);
    gauge("rtls_db_checkpoint_max_ms", "Longest WAL checkpoint, ms.", st.checkpoint_max_ms);
    gauge("rtls_db_checkpoint_writer_held_max_ms",
          "Longest a write waited for a checkpoint's last round, ms.", st.writer_held_max_ms);
    gauge("rtls_db_wal_pages", "WAL length after the last commit, pages.",
          static_cast<double>(st.wal_pages));
    gauge("rtls_db_sqlite_memory_bytes",
          "SQLite's heap in the process (page caches, statements), bytes.",
          static_cast<double>(st.sqlite_memory_bytes));
  }
  return out;
}

}  // namespace

void RegisterHealthRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  rc.svr->Get("/healthz", [ctx](const httplib::Request&, httplib::Response& res) {
    if (ctx->writer != nullptr) {
      const db::StoreHealth health = ctx->writer->health();
      if (!health.ok) {
        std::string body = DbUnhealthyJson("db: " + health.message, health.code);
        if (ctx->bus != nullptr) {
          // --bus: what else the node has (its lost list names the store too).
          bool bus_ok = true;
          body.pop_back();  // the closing brace
          body += ",\"node\":" + ctx->bus->HealthJson(&bus_ok) + "}";
        }
        return SendJson(res, 503, body);
      }
    }
    if (ctx->bus != nullptr) {
      // --bus: the node's role, its bus connection, the shards it runs and what it has lost.
      bool ok = true;
      const std::string bus = ctx->bus->HealthJson(&ok);
      return SendJson(res, ok ? 200 : 503, NodeHealthJson(ok, ctx->pipeline->queue_depth(), bus));
    }
    SendJson(res, 200, HealthJson(ctx->pipeline->queue_depth()));
  });

  const ConnectionServer* connections = rc.connections;
  rc.svr->Get("/metrics", [ctx, connections](const httplib::Request&, httplib::Response& res) {
    res.status = 200;
    std::string text = MetricsText(*ctx);
    if (connections != nullptr) text += ConnectionMetricsText(*connections);
    if (ctx->anchors != nullptr) text += ctx->anchors->MetricsText();
    if (ctx->bus != nullptr) text += ctx->bus->MetricsText();
    res.set_content(std::move(text), "text/plain; version=0.0.4");
  });
}

}  // namespace rtls::server
