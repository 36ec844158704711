// POST /api/v1/login and /api/v1/logout (issue #19): the web page's login. The read token (or the
// admin token) in a JSON body {"token": "..."} is answered with an HttpOnly, SameSite=Strict cookie
// (auth.h) that stands in for the read token on REST reads and the /ws/live handshake, so that the
// page needs no ?token= in its URL (browser history, proxy logs). Bearer tokens work as before.
#include <nlohmann/json.hpp>
#include <string>

#include "server/routes.h"

namespace rtls::server {
namespace {

// Behind a TLS proxy (docs/tls.md) the cookie is marked Secure.
bool ViaTls(const httplib::Request& req) {
  std::string proto = req.get_header_value("X-Forwarded-Proto");
  for (char& c : proto) c = static_cast<char>(c >= 'A' && c <= 'Z' ? c - 'A' + 'a' : c);
  return proto == "https";
}

}  // namespace

void RegisterLoginRoutes(const RouteContext& rc) {
  const HttpContext* ctx = rc.ctx;
  rc.svr->Post("/api/v1/login", [ctx](const httplib::Request& req, httplib::Response& res) {
    const nlohmann::json body = nlohmann::json::parse(req.body, nullptr, false);
    if (body.is_discarded() || !body.is_object()) {
      return SendError(res, 400, "body: expected a JSON object {\"token\": \"...\"}",
                       "invalid_body");
    }
    const auto token = body.find("token");
    if (token == body.end() || !token->is_string()) {
      return SendError(res, 400, "token: expected a string", "invalid_body");
    }
    const std::string& value = token->get_ref<const std::string&>();
    if (ctx->settings->tokens.read.empty()) {
      return SendJson(res, 200, LoginJson("open"));  // reads need no token: nothing to keep
    }
    const AuthResult auth = ctx->auth->Check(Access::kRead, value);
    if (auth != AuthResult::kOk) {
      ctx->metrics->auth_failures.fetch_add(1, std::memory_order_relaxed);
      return SendJson(res, AuthStatus(auth), AuthErrorJson(auth));
    }
    res.set_header("Set-Cookie", LoginSetCookie(value, ViaTls(req)));
    res.set_header("Cache-Control", "no-store");
    SendJson(res, 200, LoginJson("cookie"));
  });
  rc.svr->Post("/api/v1/logout", [](const httplib::Request& req, httplib::Response& res) {
    res.set_header("Set-Cookie", LogoutSetCookie(ViaTls(req)));
    res.set_header("Cache-Control", "no-store");
    SendJson(res, 200, LoginJson("none"));
  });
}

}  // namespace rtls::server
