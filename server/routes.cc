#include "server/routes.h"

#include <utility>

#include "server/wire.h"

namespace rtls::server {

void SendJson(httplib::Response& res, int status, std::string body) {
  res.status = status;
  res.set_content(std::move(body), "application/json");
}

void SendError(httplib::Response& res, int status, std::string_view message,
               std::string_view code) {
  SendJson(res, status, ErrorJson(message, code));
}

QueryParams Params(const httplib::Request& req) {
  QueryParams out;
  for (const auto& [name, value] : req.params) out.emplace_back(name, value);
  return out;
}

}  // namespace rtls::server
