// Bearer tokens (CONTRACT.md section 6). Each kind of access needs its token where one is set;
// the admin token is accepted everywhere. Comparison is constant-time in the token's content, and
// tokens are never logged. Immutable after construction: safe from any thread.
#pragma once

#include <string>
#include <string_view>

#include "server/settings.h"

namespace rtls::server {

enum class Access { kRead, kIngest, kAdmin };

enum class AuthResult {
  kOk,
  kMissing,    // a token is needed and none was given: 401
  kInvalid,    // the token is none of the configured ones: 401
  kWrongKind,  // a valid token of another kind: 403
};

class Authorizer {
 public:
  explicit Authorizer(Tokens tokens) : tokens_(std::move(tokens)) {}
  // `token` is "" when the request carried none.
  AuthResult Check(Access access, std::string_view token) const;

 private:
  Tokens tokens_;
};

// The token of an "Authorization: Bearer <token>" header value; "" when it is not one.
std::string_view BearerToken(std::string_view authorization);

// Constant-time in the content of the strings (the length may leak, as it does anywhere).
bool ConstantTimeEquals(std::string_view a, std::string_view b);

// The page's login (issue #19): POST /api/v1/login answers Set-Cookie with the read (or admin)
// token in an HttpOnly, SameSite=Strict cookie, so that the page needs no ?token= in its URL.
// The cookie is accepted in place of a Bearer token for read access only (REST reads, the
// /ws/live handshake), never for ingest or admin access.
inline constexpr std::string_view kLoginCookie = "rtls_token";
// The token of the login cookie in a "Cookie:" header value ("a=b; rtls_token=..."),
// percent-decoded; "" when there is none.
std::string CookieToken(std::string_view cookie_header);
// Set-Cookie values: the login cookie for `token` (`secure`: with Secure, for a request that came
// through TLS), and the one that clears it.
std::string LoginSetCookie(std::string_view token, bool secure);
std::string LogoutSetCookie(bool secure);

// HTTP status and {"error","code"} JSON of a failed check.
int AuthStatus(AuthResult result);
std::string AuthErrorJson(AuthResult result);

}  // namespace rtls::server
