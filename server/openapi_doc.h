// The OpenAPI 3.1 document of our REST API (docs/api/openapi.json), built into the server and
// served at GET /api/v1/openapi.json.
#pragma once

#include <string_view>

namespace rtls::server {

std::string_view OpenApiDocument();

}  // namespace rtls::server
