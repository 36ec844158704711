// GET /api/v1/export (CONTRACT.md section 3): the stored tracks as CSV, GeoJSON or NDJSON, streamed
// chunk by chunk (db/export.h writes the formats), optionally smoothed.
#include <atomic>
#include <cstdio>
#include <exception>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "core/smoother.h"
#include "db/export.h"
#include "server/routes.h"

namespace rtls::server {
namespace {

// Replaces each track's fixes with the fixed-interval smoother's (core/smoother.h).
db::TrackTransform SmoothTransform(std::shared_ptr<const core::Site> site) {
  return [site](std::vector<core::Fix>* track) {
    if (track->size() < 2) return;
    core::SmootherOptions options;
    const core::TagInfo* info = site->FindTag(track->front().tag);
    options.tracker.height = info && info->height ? *info->height : site->tag_height;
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

}  // namespace

void RegisterExportRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  // Exports being sent: each holds a worker (and a read of the store) as long as its client takes
  // to read it, so at most http.max_exports at a time (issue #19: slow-reading export clients held
  // every worker); beyond, 503 with Retry-After.
  auto active = std::make_shared<std::atomic<int>>(0);
  rc.svr->Get("/api/v1/export", [ctx, active](const httplib::Request& req, httplib::Response& res) {
    ExportQuery query;
    QueryError bad;
    if (!ParseExportQuery(Params(req), &query, &bad)) return SendJson(res, 400, bad.Json());
    db::ExportRequest request;
    request.from = query.from;
    request.to = query.to;
    request.format = query.format;
    request.tags = std::move(query.tags);
    if (query.smoothed) request.transform = SmoothTransform(ctx->pipeline->site());
    const std::string format = db::ExportFormatName(request.format);
    if (ctx->store == nullptr) return SendError(res, 503, "store: no track store", "no_store");
    db::TrackStore* store = ctx->store;
    if (active->fetch_add(1) >= ctx->settings->http.max_exports) {
      active->fetch_sub(1);
      res.set_header("Retry-After", "5");
      return SendError(res, 503,
                       "export: " + std::to_string(ctx->settings->http.max_exports) +
                           " exports are being sent (http.max_exports); retry later",
                       "busy");
    }
    // Leaves the count when the response (and the provider holding it) is done.
    std::shared_ptr<void> slot(nullptr, [active](void*) { active->fetch_sub(1); });
    const std::string content_type = db::ExportContentType(request.format);
    const std::string extension = format == "geojson" ? "geojson" : format;
    res.set_header("Content-Disposition", "attachment; filename=\"tracks." + extension + "\"");
    res.set_chunked_content_provider(
        content_type, [store, request, slot](std::size_t, httplib::DataSink& sink) {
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
}

}  // namespace rtls::server
