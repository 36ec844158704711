// GET /api/v1/config (CONTRACT.md section 6): what a client needs to know of the running server.
#include "server/routes.h"
#include "server/settings.h"
#include "server/wire.h"

#ifndef RTLS_VERSION
#define RTLS_VERSION "0.0.0"
#endif

namespace rtls::server {

void RegisterConfigRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  const std::function<int()> http_port = rc.http_port;
  rc.svr->Get("/api/v1/config", [ctx, http_port](const httplib::Request&, httplib::Response& res) {
    const Settings& s = *ctx->settings;
    const std::string solver = SolverOptionsJson(s.engine.solver);
    const std::string twr_formula = core::TwrFormulaName(s.engine.twr_formula);
    ConfigView view;
    view.http_port = http_port ? http_port() : 0;
    view.ws_port = ctx->ws_port ? ctx->ws_port() : 0;
    view.version = RTLS_VERSION;
    view.solver_json = solver;
    view.twr_formula = twr_formula;
    view.twr_window_ms = s.engine.twr_window * 1000.0;
    view.tracking = s.engine.tracking;
    view.strict_tags = s.engine.strict_tags;
    view.flush_interval_ms = s.flush_interval_ms;
    view.auth_read = !s.tokens.read.empty();
    view.auth_ingest = !s.tokens.ingest.empty();
    view.max_body_bytes = s.limits.max_body_bytes;
    view.max_reports_per_body = s.limits.max_reports;
    view.site = ctx->pipeline->site()->name;
    SendJson(res, 200, ConfigJson(view));
  });
}

}  // namespace rtls::server
