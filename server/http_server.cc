#include "server/http_server.h"

#include <httplib.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <optional>
#include <sys/stat.h>
#include <thread>
#include <utility>
#include <vector>

#include "core/fix_json.h"
#include "core/smoother.h"
#include "db/error.h"
#include "db/export.h"
#include "db/track_json.h"
#include "server/anchor_routes.h"
#include "server/codec.h"
#include "server/http_connections.h"
#include "server/query_params.h"

#ifndef RTLS_VERSION
#define RTLS_VERSION "0.0.0"
#endif

namespace rtls::server {
namespace {

constexpr auto kQueryTimeout = std::chrono::milliseconds(5000);

void SendJson(httplib::Response& res, int status, std::string body) {
  res.status = status;
  res.set_content(std::move(body), "application/json");
}

void SendError(httplib::Response& res, int status, std::string_view message, std::string_view code) {
  SendJson(res, status, ErrorJson(message, code));
}

// The query's (name, value) pairs in their order, decoded (query_params.h checks them).
QueryParams Params(const httplib::Request& req) {
  QueryParams out;
  for (const auto& [name, value] : req.params) out.emplace_back(name, value);
  return out;
}

bool IsDirectory(const std::string& path) {
  struct stat st {};
  return !path.empty() && stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

void AppendTagJson(const TagSummary& tag, std::string* out) {
  *out += "{\"id\":";
  core::AppendJsonString(tag.id, out);
  *out += ",\"kind\":";
  core::AppendJsonString(core::TagKindName(tag.kind), out);
  *out += ",\"last\":";
  if (tag.last) {
    core::AppendFixJson(*tag.last, out);
  } else {
    *out += "null";
  }
}

const char* StatusCode(int status) {
  switch (status) {
    case 400: return "bad_request";
    case 401: return "unauthorized";
    case 403: return "forbidden";
    case 404: return "not_found";
    case 405: return "method_not_allowed";
    case 413: return "too_large";
    case 414: return "uri_too_long";
    case 416: return "range_not_satisfiable";
    case 503: return "unavailable";
    default: return status >= 500 ? "internal" : "error";
  }
}

}  // namespace

struct HttpServer::Impl {
  Impl(HttpContext c, std::string b, int p) : ctx(std::move(c)), bind(std::move(b)), requested_port(p) {}

  static ConnectionOptions Connections(const HttpSettings& http) {
    ConnectionOptions o;
    o.threads = static_cast<std::size_t>(http.threads);
    o.max_threads = static_cast<std::size_t>(std::max(http.threads, http.max_threads));
    o.max_connections = static_cast<std::size_t>(http.max_connections);
    return o;
  }

  HttpContext ctx;
  const std::string bind;
  const int requested_port;
  // Idle keep-alive connections and slow heads hold no worker: see http_connections.h.
  ConnectionServer svr{Connections(ctx.settings->http)};
  std::thread thread;
  std::atomic<bool> listen_returned{false};  // set by `thread` when listen_after_bind returns
  int port = 0;
  bool started = false;

  // Which token a request needs; nullopt: open (static files, /healthz, CORS preflight).
  static std::optional<Access> AccessFor(const httplib::Request& req) {
    if (req.method == "OPTIONS") return std::nullopt;
    if (req.path == "/api/v1/reports") return Access::kIngest;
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
      // header otherwise. Tokens travel in the Authorization header, never in cookies, so no
      // Allow-Credentials.
      if (!origin.empty()) {
        res.set_header("Access-Control-Allow-Origin", origin);
        res.set_header("Access-Control-Expose-Headers", "Retry-After, Content-Disposition");
        res.set_header("Vary", "Origin");
      }
      const std::optional<Access> access = AccessFor(req);
      if (!access) return httplib::Server::HandlerResponse::Unhandled;
      const std::string header = req.get_header_value("Authorization");
      const AuthResult auth = ctx.auth->Check(*access, BearerToken(header));
      if (auth == AuthResult::kOk) return httplib::Server::HandlerResponse::Unhandled;
      ctx.metrics->auth_failures.fetch_add(1, std::memory_order_relaxed);
      if (AuthStatus(auth) == 401) res.set_header("WWW-Authenticate", "Bearer");
      SendJson(res, AuthStatus(auth), AuthErrorJson(auth));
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

    svr.Post("/api/v1/reports", [this](const httplib::Request& req, httplib::Response& res) {
      const std::string type = req.get_header_value("Content-Type");
      const bool ndjson = type.find("ndjson") != std::string::npos;
      IngestReply reply = ctx.ingestor->Handle(req.body, ndjson);
      if (reply.retry_after_s > 0) res.set_header("Retry-After", std::to_string(reply.retry_after_s));
      SendJson(res, reply.status, std::move(reply.body));
    });

    if (ctx.anchors != nullptr) RegisterAnchorRoutes(svr, ctx.anchors);

    svr.Get("/api/v1/site", [this](const httplib::Request&, httplib::Response& res) {
      SendJson(res, 200, core::SiteToJson(ctx.pipeline->site()));
    });

    svr.Get("/api/v1/positions", [this](const httplib::Request&, httplib::Response& res) {
      SendJson(res, 200, FixesJson(ctx.pipeline->LatestFixes()));
    });

    svr.Get("/api/v1/tags", [this](const httplib::Request&, httplib::Response& res) {
      std::string out = "[";
      bool first = true;
      for (const TagSummary& tag : ctx.pipeline->Tags()) {
        if (!first) out.push_back(',');
        first = false;
        AppendTagJson(tag, &out);
        out.push_back('}');
      }
      out.push_back(']');
      SendJson(res, 200, std::move(out));
    });

    svr.Get(R"(/api/v1/tags/([^/]+))", [this](const httplib::Request& req, httplib::Response& res) {
      const std::string id = req.matches[1];
      if (!core::IsValidId(id)) {
        return SendError(res, 400, "id: expected a tag id of 1-64 characters from [A-Za-z0-9._:-]",
                         "bad_parameter");
      }
      std::optional<TagSummary> tag = ctx.pipeline->Tag(id);
      if (!tag && ctx.store != nullptr) {
        if (auto rec = ctx.store->Tag(id)) {
          tag = TagSummary{id, core::TagKindFromName(rec->kind).value_or(core::TagKind::kUnknown), {}};
        }
      }
      if (!tag) return SendError(res, 404, "id: no tag \"" + id + "\"", "not_found");
      std::string out;
      AppendTagJson(*tag, &out);
      if (tag->kind == core::TagKind::kItem) {
        out += ",\"item\":";
        std::optional<std::optional<core::ItemEstimate>> item =
            ctx.pipeline->Query<std::optional<core::ItemEstimate>>(
                [id](const core::Engine& engine) { return engine.Item(id); }, kQueryTimeout);
        std::optional<db::ItemRecord> stored;
        if (!(item && *item) && ctx.store != nullptr) stored = ctx.store->Item(id);
        if (item && *item) {
          out += ItemJson(**item);
        } else if (stored) {
          // After a restart the engine has not re-estimated the item yet: the stored estimate.
          const db::ItemRecord& rec = *stored;
          core::ItemEstimate est;
          est.pos = rec.pos;
          est.sigma = rec.sigma;
          est.since = rec.since;
          est.shelf = rec.shelf;
          est.zone = rec.zone;
          out += ItemJson(est);
        } else {
          out += "null";
        }
      }
      out.push_back('}');
      SendJson(res, 200, std::move(out));
    });

    svr.Get(R"(/api/v1/tags/([^/]+)/track)", [this](const httplib::Request& req, httplib::Response& res) {
      const std::string id = req.matches[1];
      if (!core::IsValidId(id)) {
        return SendError(res, 400, "id: expected a tag id of 1-64 characters from [A-Za-z0-9._:-]",
                         "bad_parameter");
      }
      TrackQuery query;
      QueryError bad;
      if (!ParseTrackQuery(Params(req), &query, &bad)) return SendJson(res, 400, bad.Json());
      const double from = query.from;
      const double to = query.to;
      const long limit = query.limit;
      if (ctx.store == nullptr) return SendError(res, 503, "store: no track store", "no_store");
      // Straight from the stored JSON text of each fix (db/track_json.h) into this worker thread's
      // reused buffer, sent from there: an hour of 10 Hz is ~10 MB, and a fresh string per answer
      // (plus httplib's copy into res.body) cost more in page faults than building it.
      thread_local std::string body;
      if (body.capacity() > (std::size_t{64} << 20)) std::string().swap(body);  // after a huge one
      body.clear();
      db::AppendTrackJson(*ctx.store, id, from, to, static_cast<int>(limit), &body);
      const std::string* data = &body;  // the provider runs in this thread, before its next request
      res.status = 200;
      res.set_content_provider(
          data->size(), "application/json",
          [data](std::size_t offset, std::size_t length, httplib::DataSink& sink) {
            const std::size_t n = std::min<std::size_t>(length, std::size_t{1} << 20);
            return sink.write(data->data() + offset, n);
          });
    });

    svr.Get("/api/v1/zones", [this](const httplib::Request&, httplib::Response& res) {
      const core::Site& site = ctx.pipeline->site();
      std::vector<std::string> ids;
      for (const core::Zone& z : site.zones) ids.push_back(z.id);
      const double t_now = ctx.pipeline->LatestTime();
      auto stats = ctx.pipeline->Query<std::vector<core::ZoneStats>>(
          [ids, t_now](const core::Engine& engine) {
            std::vector<core::ZoneStats> out;
            for (const std::string& id : ids) out.push_back(engine.Stats(id, t_now));
            return out;
          },
          kQueryTimeout);
      if (!stats) return SendError(res, 503, "zones: the engine is busy, retry", "busy");
      std::string out = "[";
      for (std::size_t i = 0; i < site.zones.size(); ++i) {
        const core::Zone& z = site.zones[i];
        if (i > 0) out.push_back(',');
        out += "{\"id\":";
        core::AppendJsonString(z.id, &out);
        out += ",\"name\":";
        core::AppendJsonString(z.name, &out);
        out += ",\"polygon\":[";
        for (std::size_t k = 0; k < z.polygon.size(); ++k) {
          if (k > 0) out.push_back(',');
          out.push_back('[');
          core::AppendJsonNumber(z.polygon[k].x(), &out);
          out.push_back(',');
          core::AppendJsonNumber(z.polygon[k].y(), &out);
          out.push_back(']');
        }
        out += "],\"stats\":";
        out += ZoneStatsJson((*stats)[i]);
        out.push_back('}');
      }
      out.push_back(']');
      SendJson(res, 200, std::move(out));
    });

    svr.Get("/api/v1/export", [this](const httplib::Request& req, httplib::Response& res) {
      ExportQuery query;
      QueryError bad;
      if (!ParseExportQuery(Params(req), &query, &bad)) return SendJson(res, 400, bad.Json());
      db::ExportRequest request;
      request.from = query.from;
      request.to = query.to;
      request.format = query.format;
      request.tags = std::move(query.tags);
      if (query.smoothed) request.transform = SmoothTransform();
      const std::string format = db::ExportFormatName(request.format);
      if (ctx.store == nullptr) return SendError(res, 503, "store: no track store", "no_store");
      db::TrackStore* store = ctx.store;
      const std::string content_type = db::ExportContentType(request.format);
      const std::string extension = format == "geojson" ? "geojson" : format;
      res.set_header("Content-Disposition", "attachment; filename=\"tracks." + extension + "\"");
      res.set_chunked_content_provider(
          content_type, [store, request](std::size_t, httplib::DataSink& sink) {
            try {
              db::ExportTracks(*store, request, [&sink](std::string_view chunk) {
                return sink.write(chunk.data(), chunk.size());
              });
            } catch (const std::exception& e) {
              // Headers are gone already: end the stream short; the client sees a broken chunked
              // body rather than a silently truncated file.
              std::fprintf(stderr, "rtls-server: export failed: %s\n", e.what());
              return false;
            }
            sink.done();
            return true;
          });
    });

    svr.Get("/api/v1/config", [this](const httplib::Request&, httplib::Response& res) {
      const Settings& s = *ctx.settings;
      std::string out = "{\"http_port\":" + std::to_string(port) +
                        ",\"ws_port\":" + std::to_string(ctx.ws_port ? ctx.ws_port() : 0) +
                        ",\"version\":\"" RTLS_VERSION "\",\"solver\":" +
                        SolverOptionsJson(s.engine.solver) + ",\"twr_formula\":\"" +
                        core::TwrFormulaName(s.engine.twr_formula) + "\",\"twr_window_ms\":";
      core::AppendJsonNumber(s.engine.twr_window * 1000.0, &out);
      out += ",\"tracking\":";
      out += s.engine.tracking ? "true" : "false";
      out += ",\"strict_tags\":";
      out += s.engine.strict_tags ? "true" : "false";
      out += ",\"flush_interval_ms\":" + std::to_string(s.flush_interval_ms);
      out += ",\"ws_paths\":{\"live\":\"/ws/live\",\"ingest\":\"/ws/ingest\"}";
      out += ",\"auth\":{\"read\":";
      out += s.tokens.read.empty() ? "false" : "true";
      out += ",\"ingest\":";
      out += s.tokens.ingest.empty() ? "false" : "true";
      out += "},\"limits\":{\"max_body_bytes\":" + std::to_string(s.limits.max_body_bytes) +
             ",\"max_reports_per_body\":" + std::to_string(s.limits.max_reports) + "}";
      out += ",\"site\":";
      core::AppendJsonString(ctx.pipeline->site().name, &out);
      out.push_back('}');
      SendJson(res, 200, std::move(out));
    });

    svr.Get("/healthz", [this](const httplib::Request&, httplib::Response& res) {
      if (ctx.writer != nullptr) {
        const db::StoreHealth health = ctx.writer->health();
        if (!health.ok) {
          std::string out = "{\"error\":";
          core::AppendJsonString("db: " + health.message, &out);
          out += ",\"code\":\"db_unhealthy\",\"db_code\":" + std::to_string(health.code) + "}";
          return SendJson(res, 503, std::move(out));
        }
      }
      SendJson(res, 200,
               "{\"status\":\"ok\",\"db\":\"ok\",\"queue_depth\":" +
                   std::to_string(ctx.pipeline->queue_depth()) + "}");
    });

    svr.Get("/metrics", [this](const httplib::Request&, httplib::Response& res) {
      res.status = 200;
      res.set_content(MetricsText() + ConnectionMetricsText() +
                          (ctx.anchors != nullptr ? ctx.anchors->MetricsText() : std::string()),
                      "text/plain; version=0.0.4");
    });

    svr.set_error_handler(httplib::Server::HandlerWithResponse([](const httplib::Request& req,
                                                                  httplib::Response& res) {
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
      res.set_content(ErrorJson(message, StatusCode(res.status)), "application/json");
      return httplib::Server::HandlerResponse::Handled;
    }));

    svr.set_exception_handler([](const httplib::Request& req, httplib::Response& res,
                                 std::exception_ptr ep) {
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
      std::fprintf(stderr, "rtls-server: %s %s failed: %s\n", req.method.c_str(), req.path.c_str(),
                   what.c_str());
      res.status = status;
      res.set_content(ErrorJson(req.path + ": " + what, code), "application/json");
    });
  }

  db::TrackTransform SmoothTransform() const {
    const core::Site& site = ctx.pipeline->site();
    return [&site](std::vector<core::Fix>* track) {
      if (track->size() < 2) return;
      core::SmootherOptions options;
      const core::TagInfo* info = site.FindTag(track->front().tag);
      options.tracker.height = info && info->height ? *info->height : site.tag_height;
      std::vector<core::TrackPoint> points;
      points.reserve(track->size());
      for (const core::Fix& f : *track) points.push_back({f.t, f.pos, f.cov});
      const std::vector<core::SmoothedPoint> smoothed = core::SmoothTrack(points, options);
      for (std::size_t i = 0; i < track->size() && i < smoothed.size(); ++i) {
        if (!smoothed[i].valid) continue;
        (*track)[i].pos = smoothed[i].pos;
        (*track)[i].cov = smoothed[i].cov;
        (*track)[i].filtered = true;
      }
    };
  }

  std::string ConnectionMetricsText() const {
    const ConnectionStats c = svr.stats();
    std::string out;
    auto gauge = [&out](const char* name, const char* help, std::size_t v) {
      AppendMetric(name, "gauge", help, static_cast<double>(v), &out);
    };
    auto counter = [&out](const char* name, const char* help, std::int64_t v) {
      AppendMetric(name, "counter", help, static_cast<double>(v), &out);
    };
    gauge("rtls_http_connections", "Open HTTP connections.", c.open);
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
    counter("rtls_http_idle_closed_total", "Keep-alive connections closed after keep_alive_timeout_s.",
            c.idle_closed);
    return out;
  }

  std::string MetricsText() const {
    const Metrics& m = *ctx.metrics;
    std::string out;
    auto counter = [&out](const char* name, const char* help, const std::atomic<std::int64_t>& v) {
      AppendMetric(name, "counter", help, static_cast<double>(v.load(std::memory_order_relaxed)), &out);
    };
    auto gauge = [&out](const char* name, const char* help, double v) {
      AppendMetric(name, "gauge", help, v, &out);
    };
    counter("rtls_http_requests_total", "HTTP requests received.", m.http_requests);
    counter("rtls_ingest_bodies_total", "Ingest bodies (POST bodies and /ws/ingest frames).", m.ingest_bodies);
    counter("rtls_reports_received_total", "Reports in decoded ingest bodies.", m.reports_received);
    counter("rtls_reports_accepted_total", "Reports queued for the engine.", m.reports_accepted);
    counter("rtls_reports_rejected_total", "Reports rejected by validation.", m.reports_rejected);
    counter("rtls_reports_overload_total", "Reports in bodies refused with 503.", m.reports_refused_overload);
    counter("rtls_ingest_503_total", "Ingest answers 503 (engine or db queue full or behind).",
            m.ingest_overloaded);
    counter("rtls_ingest_bad_body_total", "Ingest bodies answered 400 or 413.", m.ingest_bad_body);
    counter("rtls_engine_refused_total", "Measurements the engine refused after decoding.", m.engine_refused);
    counter("rtls_fixes_total", "Fixes produced by the engine.", m.fixes);
    counter("rtls_zone_events_total", "Zone enter/exit events.", m.zone_events);
    counter("rtls_writer_waits_total", "Times the engine worker waited for room in the db queue.",
            m.writer_retries);
    counter("rtls_auth_failures_total", "Answers 401 or 403.", m.auth_failures);
    counter("rtls_ws_connections_total", "WebSocket connections accepted.", m.ws_connections);
    counter("rtls_ws_dropped_slow_total", "Live clients dropped for a full send queue.", m.ws_dropped_slow);
    counter("rtls_ws_messages_sent_total", "WebSocket messages sent.", m.ws_messages_sent);
    counter("rtls_sim_reports_total", "Reports fed by the simulator.", m.sim_reports);
    counter("rtls_sim_skipped_total", "Simulated reports skipped while the engine was behind.",
            m.sim_skipped);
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
      gauge("rtls_db_queue_rows", "Rows accepted and not yet committed.", static_cast<double>(s.queue_rows));
      gauge("rtls_db_queue_capacity", "Capacity of the db queue.", static_cast<double>(s.queue_capacity));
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
      AppendMetric("rtls_db_checkpoint_errors_total", "counter",
                   "WAL checkpoint rounds that failed.", static_cast<double>(st.checkpoint_errors),
                   &out);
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
  s.svr.set_file_extension_and_mimetype_mapping("mjs", "text/javascript");
  s.svr.set_file_extension_and_mimetype_mapping("js", "text/javascript");
  s.svr.set_file_extension_and_mimetype_mapping("map", "application/json");
  s.svr.set_file_extension_and_mimetype_mapping("geojson", "application/geo+json");
  s.svr.set_file_extension_and_mimetype_mapping("webmanifest", "application/manifest+json");
  s.svr.set_file_extension_and_mimetype_mapping("ico", "image/x-icon");
  s.svr.set_file_extension_and_mimetype_mapping("woff2", "font/woff2");
  s.Routes();
  // httplib refuses paths with ".." segments itself (detail::is_valid_path) before the mount.
  if (IsDirectory(s.ctx.web_root)) {
    s.svr.set_mount_point("/", s.ctx.web_root,
                          {{"Cache-Control", "no-cache"}, {"X-Content-Type-Options", "nosniff"}});
  }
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
