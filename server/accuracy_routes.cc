// GET /api/v1/accuracy/grid[?step=M][&zone=ID]: the Cramer-Rao bound per cell, computed exactly as
// the engine predicts its zones' accuracy (core::PredictionGridOptions, EngineOptions::prediction).
// Without `zone` the grid spans the site's bounds at `step` (default 0.5 m); with it, the zone's
// polygon at the engine's own 1 m step, so that its mean_rmse is the zone's stats.predicted.rmse.
// The site is fixed while the server runs: each answer is computed once and kept.
#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "core/bounds.h"
#include "core/engine.h"
#include "core/site.h"
#include "core/site_geometry.h"
#include "server/routes.h"

namespace rtls::server {
namespace {

struct Cache {
  std::mutex mu;
  std::map<std::pair<std::string, long>, std::shared_ptr<const std::string>> answers;
  std::unique_ptr<core::LosIndex> los;  // built on first use
};

}  // namespace

void RegisterAccuracyRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  auto cache = std::make_shared<Cache>();
  rc.svr->Get("/api/v1/accuracy/grid", [ctx, cache](const httplib::Request& req,
                                                    httplib::Response& res) {
    const core::Site& site = ctx->pipeline->site();
    const core::PredictionOptions& prediction = ctx->settings->engine.prediction;
    AccuracyGridQuery query;
    QueryError bad;
    if (!ParseAccuracyGridQuery(Params(req), &query, &bad)) return SendJson(res, 400, bad.Json());
    const std::string& zone = query.zone;
    const double step = query.step;
    std::vector<core::Vec2> polygon;
    if (zone.empty()) {
      const core::Vec2 lo = site.bounds_min, hi = site.bounds_max;
      polygon = {lo, {hi.x(), lo.y()}, hi, {lo.x(), hi.y()}};
    } else {
      const auto it = std::find_if(site.zones.begin(), site.zones.end(),
                                   [&zone](const core::Zone& z) { return z.id == zone; });
      if (it == site.zones.end()) {
        return SendError(res, 404, "zone: no zone " + zone + " in the site", "not_found");
      }
      polygon = it->polygon;
    }
    const std::pair<std::string, long> key(zone, std::lround(step * 1000.0));
    std::lock_guard<std::mutex> lock(
        cache->mu);  // one computation at a time; later ones are cached
    auto found = cache->answers.find(key);
    if (found == cache->answers.end()) {
      if (!cache->los) cache->los = std::make_unique<core::LosIndex>(site);
      std::vector<core::Vec3> anchors;
      anchors.reserve(site.anchors.size());
      for (const core::Anchor& a : site.anchors) anchors.push_back(a.pos);
      const core::GridOptions options =
          core::PredictionGridOptions(site, prediction, anchors, *cache->los, step);
      const core::AccuracyGrid g = core::PredictAccuracyGrid(anchors, polygon, options);
      auto body = std::make_shared<const std::string>(AccuracyGridJson(g, zone, site, prediction));
      found = cache->answers.emplace(key, std::move(body)).first;
    }
    SendJson(res, 200, *found->second);
  });
}

}  // namespace rtls::server
