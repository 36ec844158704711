// GET /api/v1/openapi.json: the OpenAPI document of this API (docs/api/openapi.json).
#include <string>

#include "server/openapi_doc.h"
#include "server/routes.h"

namespace rtls::server {

void RegisterApiDocRoutes(const RouteContext& rc) {
  rc.svr->Get("/api/v1/openapi.json", [](const httplib::Request&, httplib::Response& res) {
    SendJson(res, 200, std::string(OpenApiDocument()));
  });
}

}  // namespace rtls::server
