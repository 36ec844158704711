// GET /api/v1/zones: the site's zones with their live and predicted statistics.
#include <algorithm>
#include <memory>
#include <string>
#include <vector>

#include "db/wall_clock.h"
#include "server/routes.h"
#include "server/wire.h"

namespace rtls::server {

void RegisterZoneRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  rc.svr->Get("/api/v1/zones", [ctx](const httplib::Request&, httplib::Response& res) {
    const std::shared_ptr<const core::Site> current = ctx->pipeline->site();
    const core::Site& site = *current;
    std::vector<std::string> ids;
    for (const core::Zone& z : site.zones) ids.push_back(z.id);
    // Live against the receive clock: a latest t ahead of it (a store written before
    // limits.max_future_s had its default) moves no window.
    double t_now = ctx->pipeline->LatestTime();
    const double future = ctx->settings->limits.max_future_s;
    if (future > 0.0) {
      t_now = std::min(t_now, db::WallClockNow() + future);
    }
    auto stats = ctx->pipeline->Query<std::vector<core::ZoneStats>>(
        [ids, t_now](const core::Engine& engine) {
          std::vector<core::ZoneStats> out;
          for (const std::string& id : ids) out.push_back(engine.Stats(id, t_now));
          return out;
        },
        kQueryTimeout);
    if (!stats) return SendError(res, 503, "zones: the engine is busy, retry", "busy");
    SendJson(res, 200, ZonesJson(site.zones, *stats));
  });
}

}  // namespace rtls::server
