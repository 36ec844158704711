// Bearer tokens: which token opens which access, and the header parsing.
#include "server/auth.h"

#include <gtest/gtest.h>

namespace rtls::server {
namespace {

TEST(Auth, AServerWithoutTokensIsOpen) {
  const Authorizer auth(Tokens{});
  EXPECT_EQ(auth.Check(Access::kRead, ""), AuthResult::kOk);
  EXPECT_EQ(auth.Check(Access::kIngest, ""), AuthResult::kOk);
  EXPECT_EQ(auth.Check(Access::kAdmin, ""), AuthResult::kOk);
}

TEST(Auth, EachAccessNeedsItsOwnTokenAndTheAdminTokenOpensAll) {
  const Authorizer auth(Tokens{"in", "rd", "ad"});
  EXPECT_EQ(auth.Check(Access::kIngest, ""), AuthResult::kMissing);
  EXPECT_EQ(auth.Check(Access::kIngest, "in"), AuthResult::kOk);
  EXPECT_EQ(auth.Check(Access::kIngest, "rd"), AuthResult::kWrongKind);
  EXPECT_EQ(auth.Check(Access::kIngest, "nope"), AuthResult::kInvalid);
  EXPECT_EQ(auth.Check(Access::kRead, "rd"), AuthResult::kOk);
  EXPECT_EQ(auth.Check(Access::kRead, "in"), AuthResult::kWrongKind);
  EXPECT_EQ(auth.Check(Access::kRead, "ad"), AuthResult::kOk);
  EXPECT_EQ(auth.Check(Access::kAdmin, "rd"), AuthResult::kWrongKind);
  EXPECT_EQ(auth.Check(Access::kAdmin, "ad"), AuthResult::kOk);
  EXPECT_EQ(AuthStatus(AuthResult::kMissing), 401);
  EXPECT_EQ(AuthStatus(AuthResult::kInvalid), 401);
  EXPECT_EQ(AuthStatus(AuthResult::kWrongKind), 403);
}

TEST(Auth, OnlyTheConfiguredKindsAreGuarded) {
  const Authorizer auth(Tokens{"in", "", ""});
  EXPECT_EQ(auth.Check(Access::kRead, ""), AuthResult::kOk);
  EXPECT_EQ(auth.Check(Access::kIngest, ""), AuthResult::kMissing);
}

TEST(Auth, WithAnyTokenSetAdminAccessNeedsTheAdminTokenEvenWhenNoneIsSet) {
  const Authorizer auth(Tokens{"in", "rd", ""});
  EXPECT_EQ(auth.Check(Access::kAdmin, ""), AuthResult::kMissing);
  EXPECT_EQ(auth.Check(Access::kAdmin, "rd"), AuthResult::kWrongKind);
  EXPECT_EQ(auth.Check(Access::kAdmin, "in"), AuthResult::kWrongKind);
  EXPECT_EQ(auth.Check(Access::kAdmin, "guess"), AuthResult::kInvalid);
  EXPECT_EQ(auth.Check(Access::kRead, "rd"), AuthResult::kOk);
}

TEST(Auth, TheLoginCookieCarriesAnyTokenEncodedAndReadsBack) {
  EXPECT_EQ(CookieToken("rtls_token=abc"), "abc");
  EXPECT_EQ(CookieToken("theme=dark; rtls_token=abc; x=1"), "abc");
  EXPECT_EQ(CookieToken("xrtls_token=abc"), "");
  EXPECT_EQ(CookieToken("rtls_tokenx=abc"), "");
  EXPECT_EQ(CookieToken(""), "");
  EXPECT_EQ(CookieToken("rtls_token="), "");
  // A token with bytes a cookie may not hold goes percent-encoded and comes back as it was.
  const std::string token = "a b;c,\"d%\\\x01\xff=";
  const std::string set = LoginSetCookie(token, false);
  ASSERT_EQ(set.rfind("rtls_token=", 0), 0u);
  const std::string value = set.substr(11, set.find(';') - 11);
  EXPECT_EQ(value.find_first_of(" ;,\"\\"), std::string::npos) << value;
  EXPECT_EQ(CookieToken("rtls_token=" + value), token);
  EXPECT_NE(set.find("; Path=/; HttpOnly; SameSite=Strict"), std::string::npos) << set;
  EXPECT_EQ(set.find("Secure"), std::string::npos);
  EXPECT_NE(LoginSetCookie("t", true).find("; Secure"), std::string::npos);
  EXPECT_NE(LogoutSetCookie(false).find("Max-Age=0"), std::string::npos);
}

TEST(Auth, ReadsTheBearerTokenOfAnAuthorizationHeader) {
  EXPECT_EQ(BearerToken("Bearer abc"), "abc");
  EXPECT_EQ(BearerToken("bearer  abc "), "abc");
  EXPECT_EQ(BearerToken("Basic abc"), "");
  EXPECT_EQ(BearerToken("Bearer "), "");
  EXPECT_EQ(BearerToken(""), "");
}

TEST(Auth, ComparesTokensExactly) {
  EXPECT_TRUE(ConstantTimeEquals("secret", "secret"));
  EXPECT_FALSE(ConstantTimeEquals("secret", "secreT"));
  EXPECT_FALSE(ConstantTimeEquals("secret", "secret2"));
  EXPECT_FALSE(ConstantTimeEquals("", "x"));
}

}  // namespace
}  // namespace rtls::server
