// GET /api/v1/accuracy/grid[?step=M][&zone=ID]: the Cramer-Rao bound per cell, computed exactly as
// the engine predicts its zones' accuracy (core::PredictionGridOptions, EngineOptions::prediction).
// Without `zone` the grid spans the site's bounds at `step` (default 0.5 m); with it, the zone's
// polygon at the engine's own 1 m step, so that its mean_rmse is the zone's stats.predicted.rmse.
// Each answer is computed once per site and kept; a new site (PUT /api/v1/site) empties the cache.
// POST: the same for a candidate site in the body; without `zone` its answer adds "zones": each
// zone's predicted CEP95 before (the running site) and after (the candidate), at the engine's 1 m.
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
#include "server/json_writer.h"
#include "server/routes.h"

namespace rtls::server {
namespace {

struct Cache {
  std::mutex mu;
  std::shared_ptr<const core::Site> site;  // the site the answers below are of
  std::map<std::pair<std::string, long>, std::shared_ptr<const std::string>> answers;
  std::unique_ptr<core::LosIndex> los;  // built on first use
};

// The polygon a grid spans: the site's bounds, or zone `zone`'s polygon (false: no such zone).
bool GridPolygon(const core::Site& site, const std::string& zone, std::vector<core::Vec2>* out) {
  if (zone.empty()) {
    const core::Vec2 lo = site.bounds_min, hi = site.bounds_max;
    *out = {lo, {hi.x(), lo.y()}, hi, {lo.x(), hi.y()}};
    return true;
  }
  const auto it = std::find_if(site.zones.begin(), site.zones.end(),
                               [&zone](const core::Zone& z) { return z.id == zone; });
  if (it == site.zones.end()) return false;
  *out = it->polygon;
  return true;
}

std::string GridJson(const core::Site& site, const core::PredictionOptions& prediction,
                     const core::LosIndex& los, const std::vector<core::Vec2>& polygon,
                     const std::string& zone, double step) {
  std::vector<core::Vec3> anchors;
  anchors.reserve(site.anchors.size());
  for (const core::Anchor& a : site.anchors) anchors.push_back(a.pos);
  const core::GridOptions options =
      core::PredictionGridOptions(site, prediction, anchors, los, step);
  const core::AccuracyGrid g = core::PredictAccuracyGrid(anchors, polygon, options);
  return AccuracyGridJson(g, zone, site, prediction);
}

// One zone's prediction as the engine makes it (1 m cells): into `w` as {"cep95", "rmse", "cells",
// "covered"}.
void ZonePrediction(const core::Site& site, const core::PredictionOptions& prediction,
                    const core::LosIndex& los, const core::Zone& zone, JsonWriter& w) {
  std::vector<core::Vec3> anchors;
  anchors.reserve(site.anchors.size());
  for (const core::Anchor& a : site.anchors) anchors.push_back(a.pos);
  const core::GridOptions options =
      core::PredictionGridOptions(site, prediction, anchors, los, 1.0);
  const core::AccuracyGrid g = core::PredictAccuracyGrid(anchors, zone.polygon, options);
  w.BeginObject().Key("cep95").Number(g.mean_cep95).Key("rmse").Number(g.mean_rmse);
  w.Key("cells").Int(g.cells).Key("covered").Int(g.covered).EndObject();
}

// The candidate's zones, each before (the running site's zone of that id, null where it has none)
// and after: "zones": [{"id", "name", "before", "after"}], appended to the grid's object `body`.
void AppendZones(const core::Site& current, const core::Site& candidate,
                 const core::PredictionOptions& prediction, std::string* body) {
  const core::LosIndex los_before(current), los_after(candidate);
  std::string zones;
  JsonWriter w(&zones);
  w.BeginArray();
  for (const core::Zone& z : candidate.zones) {
    w.BeginObject().Key("id").String(z.id).Key("name").String(z.name).Key("before");
    const auto it = std::find_if(current.zones.begin(), current.zones.end(),
                                 [&z](const core::Zone& c) { return c.id == z.id; });
    if (it == current.zones.end()) {
      w.Null();
    } else {
      ZonePrediction(current, prediction, los_before, *it, w);
    }
    w.Key("after");
    ZonePrediction(candidate, prediction, los_after, z, w);
    w.EndObject();
  }
  w.EndArray();
  if (body->empty() || body->back() != '}') return;
  body->pop_back();
  *body += ",\"zones\":" + zones + "}";
}

// A candidate site's grid is computed for each request: at most this many cells (the demo site at
// 0.25 m is 256 000).
constexpr double kMaxCandidateCells = 1e6;

}  // namespace

void RegisterAccuracyRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  auto cache = std::make_shared<Cache>();
  rc.svr->Get("/api/v1/accuracy/grid", [ctx, cache](const httplib::Request& req,
                                                    httplib::Response& res) {
    const std::shared_ptr<const core::Site> current = ctx->pipeline->site();
    const core::Site& site = *current;
    AccuracyGridQuery query;
    QueryError bad;
    if (!ParseAccuracyGridQuery(Params(req), &query, &bad)) return SendJson(res, 400, bad.Json());
    std::vector<core::Vec2> polygon;
    if (!GridPolygon(site, query.zone, &polygon)) {
      return SendError(res, 404, "zone: no zone " + query.zone + " in the site", "not_found");
    }
    const std::pair<std::string, long> key(query.zone, std::lround(query.step * 1000.0));
    // One computation at a time; later ones are cached.
    std::lock_guard<std::mutex> lock(cache->mu);
    if (cache->site != current) {
      cache->answers.clear();
      cache->los.reset();
      cache->site = current;
    }
    auto found = cache->answers.find(key);
    if (found == cache->answers.end()) {
      if (!cache->los) cache->los = std::make_unique<core::LosIndex>(site);
      auto body = std::make_shared<const std::string>(GridJson(
          site, ctx->settings->engine.prediction, *cache->los, polygon, query.zone, query.step));
      found = cache->answers.emplace(key, std::move(body)).first;
    }
    SendJson(res, 200, *found->second);
  });
  // POST: the same grid for a candidate site in the body (a planner's proposal, a survey's), which
  // changes nothing; read token (docs/api-extensions.md).
  rc.svr->Post("/api/v1/accuracy/grid", [ctx](const httplib::Request& req, httplib::Response& res) {
    AccuracyGridQuery query;
    QueryError bad;
    if (!ParseAccuracyGridQuery(Params(req), &query, &bad)) return SendJson(res, 400, bad.Json());
    core::Site site;
    if (const core::Status parsed = core::ParseSite(req.body, &site); !parsed.ok()) {
      return SendJson(res, 400, InvalidSiteJson(parsed.message()));
    }
    const core::Vec2 extent = site.bounds_max - site.bounds_min;
    if ((extent.x() / query.step + 1.0) * (extent.y() / query.step + 1.0) > kMaxCandidateCells) {
      return SendJson(res, 400,
                      InvalidSiteJson("bounds: more than 1000000 cells at this step; give a "
                                      "larger step"));
    }
    std::vector<core::Vec2> polygon;
    if (!GridPolygon(site, query.zone, &polygon)) {
      return SendError(res, 404, "zone: no zone " + query.zone + " in the site", "not_found");
    }
    const core::LosIndex los(site);
    std::string body =
        GridJson(site, ctx->settings->engine.prediction, los, polygon, query.zone, query.step);
    if (query.zone.empty()) {
      AppendZones(*ctx->pipeline->site(), site, ctx->settings->engine.prediction, &body);
    }
    SendJson(res, 200, std::move(body));
  });
}

}  // namespace rtls::server
