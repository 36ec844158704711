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

namespace {

int Hex(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

// A cookie value may hold neither spaces, quotes, commas, semicolons nor backslashes: every byte
// outside [A-Za-z0-9._~-] is percent-encoded.
std::string CookieEncode(std::string_view s) {
  static constexpr char kDigits[] = "0123456789ABCDEF";
  std::string out;
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    if ((c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' ||
        c == '_' || c == '~' || c == '-') {
      out.push_back(ch);
    } else {
      out.push_back('%');
      out.push_back(kDigits[c >> 4]);
      out.push_back(kDigits[c & 15]);
    }
  }
  return out;
}

}  // namespace

std::string CookieToken(std::string_view header) {
  while (!header.empty()) {
    const std::size_t semi = header.find(';');
    std::string_view part = header.substr(0, semi);
    while (!part.empty() && part.front() == ' ') part.remove_prefix(1);
    const std::size_t eq = part.find('=');
    if (eq != std::string_view::npos && part.substr(0, eq) == kLoginCookie) {
      std::string_view value = part.substr(eq + 1);
      while (!value.empty() && value.back() == ' ') value.remove_suffix(1);
      std::string out;
      for (std::size_t i = 0; i < value.size(); ++i) {
        if (value[i] == '%' && i + 2 < value.size() && Hex(value[i + 1]) >= 0 &&
            Hex(value[i + 2]) >= 0) {
          out.push_back(static_cast<char>(Hex(value[i + 1]) * 16 + Hex(value[i + 2])));
          i += 2;
        } else {
          out.push_back(value[i]);
        }
      }
      return out;
    }
    if (semi == std::string_view::npos) break;
    header.remove_prefix(semi + 1);
  }
  return {};
}

std::string LoginSetCookie(std::string_view token, bool secure) {
  return std::string(kLoginCookie) + "=" + CookieEncode(token) +
         "; Path=/; HttpOnly; SameSite=Strict" + (secure ? "; Secure" : "");
}

std::string LogoutSetCookie(bool secure) {
  return std::string(kLoginCookie) + "=; Path=/; Max-Age=0; HttpOnly; SameSite=Strict" +
         (secure ? "; Secure" : "");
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
