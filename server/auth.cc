#include "server/auth.h"

#include "server/codec.h"

namespace rtls::server {

bool ConstantTimeEquals(std::string_view a, std::string_view b) {
  // Compare every byte of the longer one so that the time does not depend on where they differ.
  // The accumulator is volatile so that the compiler cannot turn the loop into an early exit.
  const std::size_t n = a.size() > b.size() ? a.size() : b.size();
  volatile unsigned char diff = a.size() == b.size() ? 0 : 1;
  for (std::size_t i = 0; i < n; ++i) {
    const unsigned char x = i < a.size() ? static_cast<unsigned char>(a[i]) : 0;
    const unsigned char y = i < b.size() ? static_cast<unsigned char>(b[i]) : 0;
    diff = static_cast<unsigned char>(diff | (x ^ y));
  }
  return diff == 0;
}

AuthResult Authorizer::Check(Access access, std::string_view token) const {
  const std::string& needed = access == Access::kRead     ? tokens_.read
                              : access == Access::kIngest ? tokens_.ingest
                                                          : tokens_.admin;
  // An unset token leaves that kind of access open (a server without tokens is an open server),
  // except admin access: once any token is set, a change needs the admin token, and with none
  // set nobody may change anything (an admin route added later is not open by accident).
  const bool any_token = !tokens_.read.empty() || !tokens_.ingest.empty() || !tokens_.admin.empty();
  if (needed.empty() && !(access == Access::kAdmin && any_token)) return AuthResult::kOk;
  if (token.empty()) return AuthResult::kMissing;
  // Evaluate every comparison so that the time does not tell which token matched.
  const bool is_needed = !needed.empty() && ConstantTimeEquals(token, needed);
  const bool is_admin = !tokens_.admin.empty() && ConstantTimeEquals(token, tokens_.admin);
  const bool is_read = !tokens_.read.empty() && ConstantTimeEquals(token, tokens_.read);
  const bool is_ingest = !tokens_.ingest.empty() && ConstantTimeEquals(token, tokens_.ingest);
  if (is_needed || is_admin) return AuthResult::kOk;
  if (is_read || is_ingest) return AuthResult::kWrongKind;
  return AuthResult::kInvalid;
}

std::string_view BearerToken(std::string_view authorization) {
  constexpr std::string_view kPrefix = "Bearer ";
  if (authorization.size() <= kPrefix.size()) return {};
  for (std::size_t i = 0; i < kPrefix.size(); ++i) {
    const char c = authorization[i];
    const char lower = (c >= 'A' && c <= 'Z') ? static_cast<char>(c - 'A' + 'a') : c;
    const char want = (kPrefix[i] >= 'A' && kPrefix[i] <= 'Z')
                          ? static_cast<char>(kPrefix[i] - 'A' + 'a')
                          : kPrefix[i];
    if (lower != want) return {};
  }
  std::string_view token = authorization.substr(kPrefix.size());
  while (!token.empty() && token.front() == ' ') token.remove_prefix(1);
  while (!token.empty() && (token.back() == ' ' || token.back() == '\r')) token.remove_suffix(1);
  return token;
}

int AuthStatus(AuthResult result) { return result == AuthResult::kWrongKind ? 403 : 401; }

std::string AuthErrorJson(AuthResult result) {
  switch (result) {
    case AuthResult::kMissing:
      return ErrorJson("Authorization: a Bearer token is required", "unauthorized");
    case AuthResult::kInvalid:
      return ErrorJson("Authorization: the token is not valid", "unauthorized");
    case AuthResult::kWrongKind:
      return ErrorJson("Authorization: the token does not grant this access", "forbidden");
    case AuthResult::kOk:
      break;
  }
  return ErrorJson("ok", "ok");
}

}  // namespace rtls::server
