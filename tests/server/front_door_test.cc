// The front door's head checks (server/front_door.h), one rule at a time; the same rules against
// the real binary are in front_door_probe_test.cc.
#include "server/front_door.h"

#include <gtest/gtest.h>

namespace rtls::server {
namespace {

HeadVerdict Check(const std::string& head, FrontDoorLimits limits = {}) {
  return CheckHead(head, limits);
}

TEST(FrontDoor, AcceptsAJsonPostWithItsLengthAndAGetWithout) {
  const HeadVerdict post = Check(
      "POST /api/v1/reports?x=1 HTTP/1.1\r\nHost: a\r\nContent-Type: application/x-ndjson\r\n"
      "Content-Length: 12\r\n\r\n");
  EXPECT_EQ(post.status, 0) << post.message;
  EXPECT_EQ(post.body_bytes, 12u);
  EXPECT_EQ(post.path, "/api/v1/reports");
  const HeadVerdict get = Check("GET /healthz HTTP/1.0\nHost: a\n\n");
  EXPECT_EQ(get.status, 0) << get.message;
  EXPECT_EQ(get.body_bytes, 0u);
}

TEST(FrontDoor, OnlyApiAndV2PathsTakeABody) {
  EXPECT_TRUE(TakesBody("POST", "/api/v1/reports"));
  EXPECT_TRUE(TakesBody("PUT", "/v2/providers/locations"));
  EXPECT_FALSE(TakesBody("GET", "/api/v1/site"));
  EXPECT_FALSE(TakesBody("POST", "/healthz"));
  EXPECT_FALSE(TakesBody("POST", "/v2"));
  const HeadVerdict v =
      Check("POST /x HTTP/1.1\r\nContent-Type: application/json\r\nContent-Length: 1\r\n\r\n");
  EXPECT_EQ(v.status, 413);
}

TEST(FrontDoor, EachRefusalHasItsStatus) {
  const std::string json = "Content-Type: application/json\r\n";
  const std::string post = "POST /api/v1/reports HTTP/1.1\r\nHost: a\r\n";
  EXPECT_EQ(Check(post + json + "Content-Encoding: gzip\r\nContent-Length: 1\r\n\r\n").status, 415);
  EXPECT_EQ(Check(post + json + "Transfer-Encoding: chunked\r\n\r\n").status, 411);
  EXPECT_EQ(Check(post + json + "Transfer-Encoding: gzip, chunked\r\n\r\n").status, 501);
  EXPECT_EQ(Check(post + json + "\r\n").status, 411);
  EXPECT_EQ(Check(post + json + "Content-Length: 1\r\nTransfer-Encoding: chunked\r\n\r\n").status,
            400);
  EXPECT_EQ(Check(post + json + "Content-Length: 1\r\nContent-Length: 1\r\n\r\n").status, 400);
  EXPECT_EQ(Check(post + json + "Content-Length: +1\r\n\r\n").status, 400);
  EXPECT_EQ(Check(post + json + "Content-Length: 5000000\r\n\r\n").status, 413);
  EXPECT_EQ(Check(post + "Content-Type: text/plain\r\nContent-Length: 1\r\n\r\n").status, 415);
  EXPECT_EQ(Check(post + "Content-Length: 1\r\n\r\n").status, 415);
  EXPECT_EQ(Check(post + json + "Expect: something\r\nContent-Length: 1\r\n\r\n").status, 417);
  EXPECT_EQ(Check("GET / HTTP/1.1\r\nA: b\r\n c\r\n\r\n").status, 400);
  EXPECT_EQ(Check("GET / HTTP/1.1\r\nA b: c\r\n\r\n").status, 400);
  EXPECT_EQ(Check("GET / HTTP/1.1\r\nHost: a\r\nHost: b\r\n\r\n").status, 400);
  EXPECT_EQ(Check("GET  / HTTP/1.1\r\n\r\n").status, 400);
  EXPECT_EQ(Check("GET / HTTP/1.2\r\n\r\n").status, 505);
  FrontDoorLimits few;
  few.max_header_lines = 2;
  EXPECT_EQ(Check("GET / HTTP/1.1\r\nA: 1\r\nB: 2\r\nC: 3\r\n\r\n", few).status, 431);
}

TEST(FrontDoor, AllowedHostsCompareTheHostWithoutItsPort) {
  FrontDoorLimits limits;
  limits.allowed_hosts = {"rtls.local", "[::1]"};
  EXPECT_EQ(Check("GET / HTTP/1.1\r\nHost: RTLS.local:8080\r\n\r\n", limits).status, 0);
  EXPECT_EQ(Check("GET / HTTP/1.1\r\nHost: [::1]:8080\r\n\r\n", limits).status, 0);
  EXPECT_EQ(Check("GET / HTTP/1.1\r\nHost: evil.example\r\n\r\n", limits).status, 421);
  EXPECT_EQ(Check("GET / HTTP/1.1\r\n\r\n", limits).status, 421);
  EXPECT_EQ(HostOf("Map.Example:80"), "map.example");
}

TEST(FrontDoor, ExpectContinueIsFoundOnlyForAnAcceptedBody) {
  const std::string head =
      "POST /api/v1/reports HTTP/1.1\r\nExpect: 100-continue\r\nContent-Type: application/json\r\n"
      "Content-Length: 3\r\n\r\n";
  const HeadVerdict v = Check(head);
  ASSERT_EQ(v.status, 0) << v.message;
  ASSERT_NE(v.expect_at, std::string::npos);
  EXPECT_EQ(head.substr(v.expect_at, 6), "Expect");
}

TEST(FrontDoor, JsonMediaTypes) {
  EXPECT_TRUE(IsJsonMediaType("application/json"));
  EXPECT_TRUE(IsJsonMediaType("Application/JSON; charset=utf-8"));
  EXPECT_TRUE(IsJsonMediaType("application/geo+json"));
  EXPECT_FALSE(IsJsonMediaType("text/plain"));
  EXPECT_FALSE(IsJsonMediaType("application/x-www-form-urlencoded"));
  EXPECT_FALSE(IsJsonMediaType("+json"));
}

}  // namespace
}  // namespace rtls::server
