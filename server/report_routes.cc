// POST /api/v1/reports (CONTRACT.md section 2): the body goes to the Ingestor as it is.
#include <string>
#include <utility>

#include "server/routes.h"

namespace rtls::server {

void RegisterReportRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  rc.svr->Post("/api/v1/reports", [ctx](const httplib::Request& req, httplib::Response& res) {
    const std::string type = req.get_header_value("Content-Type");
    const bool ndjson = type.find("ndjson") != std::string::npos;
    IngestReply reply = ctx->ingestor->Handle(req.body, ndjson);
    if (reply.retry_after_s > 0) res.set_header("Retry-After", std::to_string(reply.retry_after_s));
    SendJson(res, reply.status, std::move(reply.body));
  });
}

}  // namespace rtls::server
