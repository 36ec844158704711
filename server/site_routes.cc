// GET /api/v1/site: the site in its file's schema (core::SiteToJson, the site file's format).
// PUT /api/v1/site (admin): replaces it, validated exactly as the site file is at start
// (core::ParseSite); a bad site is a 400 naming the field and changes nothing
// (docs/api-extensions.md).
#include <memory>
#include <utility>

#include "core/site.h"
#include "server/routes.h"

namespace rtls::server {

void RegisterSiteRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  rc.svr->Get("/api/v1/site", [ctx](const httplib::Request&, httplib::Response& res) {
    SendJson(res, 200, core::SiteToJson(*ctx->pipeline->site()));
  });
  rc.svr->Put("/api/v1/site", [ctx](const httplib::Request& req, httplib::Response& res) {
    if (!ctx->replace_site) {
      return SendError(res, 405, "site: this server cannot replace its site", "not_allowed");
    }
    core::Site site;
    if (const core::Status parsed = core::ParseSite(req.body, &site); !parsed.ok()) {
      return SendJson(res, 400, InvalidSiteJson(parsed.message()));
    }
    const std::shared_ptr<const core::Site> before = ctx->pipeline->site();
    core::Site applied = site;
    const SiteChangeResult result = ctx->replace_site(std::move(site), req.body);
    if (result.status != 200) return SendError(res, result.status, result.error, result.code);
    SendJson(res, 200, SiteChangeJson(*before, applied, result.persisted));
  });
}

}  // namespace rtls::server
