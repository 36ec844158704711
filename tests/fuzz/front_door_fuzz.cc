// Fuzz target: the front door's request head checks (server/front_door.h). Any bytes as a head:
// the verdict is an accepted request (a method token, a path starting the target, a body length
// within the limit and only on a path that takes one) or a refusal with a 4xx/5xx status, a
// message and a code; nothing crashes. HostOf never throws either. The same bytes as a Cookie
// header and as a token: the login cookie's value reads back as the token it was written for.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "server/auth.h"
#include "server/front_door.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view head(reinterpret_cast<const char*>(data), size);
  rtls::server::FrontDoorLimits limits;
  limits.max_body_bytes = 1 << 20;
  limits.max_header_lines = 32;
  const rtls::server::HeadVerdict v = rtls::server::CheckHead(head, limits);
  if (v.status != 0) {
    if (v.status < 400 || v.status > 599 || v.message.empty() || v.code.empty()) std::abort();
    if (v.body_bytes != 0) std::abort();
  } else {
    if (v.method.empty() || v.body_bytes > limits.max_body_bytes) std::abort();
    if (v.body_bytes > 0 && !rtls::server::TakesBody(v.method, v.path)) std::abort();
    if (v.expect_at != std::string_view::npos &&
        (v.expect_at + 6 > size || head.substr(v.expect_at, 6).size() != 6)) {
      std::abort();
    }
  }
  (void)rtls::server::HostOf(head);
  (void)rtls::server::IsJsonMediaType(head);
  (void)rtls::server::CookieToken(head);
  if (rtls::server::CookieToken(rtls::server::LoginSetCookie(head, false)) != head) std::abort();
  return 0;
}
