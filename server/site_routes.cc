// GET /api/v1/site: the site in its file's schema (core::SiteToJson, the site file's format).
#include "core/site.h"
#include "server/routes.h"

namespace rtls::server {

void RegisterSiteRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  rc.svr->Get("/api/v1/site", [ctx](const httplib::Request&, httplib::Response& res) {
    SendJson(res, 200, core::SiteToJson(ctx->pipeline->site()));
  });
}

}  // namespace rtls::server
