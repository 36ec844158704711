// GET /api/v1/accuracy/grid: the predicted-accuracy grid the zones' `predicted` figures are the mean of
// (docs/api-extensions.md). One registration function; http_server.cc calls it where routes are set up.
#pragma once

namespace httplib {
class Server;
}

namespace rtls::server {

struct HttpContext;

void RegisterAccuracyRoutes(httplib::Server& svr, const HttpContext& ctx);

}  // namespace rtls::server
