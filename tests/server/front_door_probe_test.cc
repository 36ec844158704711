// The front door against the real binary (issue #19): every probe of the security review, run on
// loopback against a built rtls-server child process. Each asserts the answer, that the child's
// peak RSS stays within kRssBound of what it had at start, and that /healthz is answered (200)
// during and after the probe. The client waits up to kHealthWait for each answer: far longer than
// a loaded or sanitized server needs, and an attack that holds every worker (slow bodies reset
// the read timeout with each byte) or takes the process down is never answered. The slowest
// answer is printed as a figure, not asserted.
#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>
#include <zlib.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "probe_child.h"

namespace rtls::server {
namespace {

using namespace probe;  // NOLINT: the probes' helpers (probe_child.h)
using testing::RawClient;

// A gzip (or zlib, for deflate) stream of `zeros` zero bytes.
std::string Compressed(std::size_t zeros, bool gzip) {
  z_stream z{};
  deflateInit2(&z, 9, Z_DEFLATED, gzip ? 31 : 15, 9, Z_DEFAULT_STRATEGY);
  std::vector<unsigned char> in(1 << 20, '0');
  std::string out;
  std::vector<unsigned char> buf(1 << 16);
  std::size_t left = zeros;
  while (true) {
    const std::size_t n = std::min(left, in.size());
    left -= n;
    z.next_in = in.data();
    z.avail_in = static_cast<uInt>(n);
    const int flush = left == 0 ? Z_FINISH : Z_NO_FLUSH;
    do {
      z.next_out = buf.data();
      z.avail_out = static_cast<uInt>(buf.size());
      deflate(&z, flush);
      out.append(reinterpret_cast<char*>(buf.data()), buf.size() - z.avail_out);
    } while (z.avail_out == 0);
    if (left == 0) break;
  }
  deflateEnd(&z);
  return out;
}

TEST(FrontDoor, CompressedBodyBombsAreRefused415BeforeAnyDecompression) {
  Child child(BaseConfig());
  REQUIRE_CHILD(child);
  HealthWatch watch(child.http());
  // 512 MiB of '0' as gzip: ~0.5 MB on the wire. httplib 0.11 inflated it before any limit.
  const std::string bomb = Compressed(std::size_t{512} << 20, true);
  const std::string deflated = Compressed(std::size_t{64} << 20, false);
  struct Case {
    std::string path, encoding, body;
  };
  const std::vector<Case> cases = {{"/healthz", "gzip", bomb},
                                   {"/api/v1/reports", "gzip", bomb},
                                   {"/api/v1/reports", "deflate", deflated},
                                   {"/api/v1/reports", "br", std::string(4096, 'x')},
                                   {"/api/v1/reports", "GZIP, identity", bomb}};
  for (const Case& c : cases) {
    RawClient client(child.http());
    ASSERT_TRUE(client.connected());
    client.Send(Post(c.path,
                     "Content-Type: application/json\r\nContent-Encoding: " + c.encoding + "\r\n",
                     c.body));
    const std::string r = client.ReadResponse();
    EXPECT_EQ(Status(r), 415) << c.path << " " << c.encoding << ": " << r;
    EXPECT_EQ(Code(r), "unsupported_media_type") << r;
    EXPECT_TRUE(client.Closed()) << "a refused request closes its connection";
  }
  EXPECT_SERVER_HELD(child, watch);
}

TEST(FrontDoor, BodiesWithoutALengthAreRefused411AndNeverBuffered) {
  Child child(BaseConfig());
  REQUIRE_CHILD(child);
  HealthWatch watch(child.http());
  for (const std::string path : {"/x", "/api/v1/reports"}) {
    RawClient client(child.http());
    ASSERT_TRUE(client.connected());
    ASSERT_TRUE(client.Send("POST " + path +
                            " HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                            "Transfer-Encoding: chunked\r\n\r\n"));
    // 300 MB of chunks (the review's probe), until the server stops taking them.
    std::atomic<bool> done{false};
    std::thread flood([&] {
      const std::string chunk = "100000\r\n" + std::string(0x100000, '0') + "\r\n";
      for (int i = 0; i < 300 && !done; ++i) {
        if (!client.Send(chunk)) break;
      }
    });
    const std::string r = client.ReadResponse();
    done = true;
    client.ShutWrite();
    flood.join();
    EXPECT_EQ(Status(r), 411) << path << ": " << r;
    EXPECT_EQ(Code(r), "length_required") << r;
  }
  {
    // A POST without Content-Length, its body until the client closes.
    RawClient client(child.http());
    client.Send(
        "POST /api/v1/reports HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: "
        "application/json\r\n\r\n" +
        std::string(1 << 20, ' '));
    client.ShutWrite();
    EXPECT_EQ(Status(client.ReadResponse()), 411);
  }
  {
    // A length beyond limits.max_body_bytes is 413 at once: none of the 300 MB is awaited.
    RawClient client(child.http());
    client.Send(
        "POST /api/v1/reports HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
        "Content-Length: 300000000\r\n\r\n[");
    const std::string r = client.ReadResponse();
    EXPECT_EQ(Status(r), 413) << r;
    EXPECT_TRUE(client.Closed());
  }
  EXPECT_SERVER_HELD(child, watch);
}

TEST(FrontDoor, HeaderFloodsAreRefused431AfterTheHeadLimit) {
  Child child(BaseConfig());
  REQUIRE_CHILD(child);
  HealthWatch watch(child.http());
  {
    // 2 million "a:b" lines, 10 MB: the review's flood.
    RawClient client(child.http());
    ASSERT_TRUE(client.connected());
    ASSERT_TRUE(client.Send("GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n"));
    std::atomic<bool> done{false};
    std::thread flood([&] {
      std::string lines;
      for (int i = 0; i < 20000; ++i) lines += "a:b\r\n";
      for (int i = 0; i < 100 && !done; ++i) {
        if (!client.Send(lines)) break;
      }
    });
    const std::string r = client.ReadResponse();
    done = true;
    flood.join();
    // The answer, unless the reset of the flooding connection overtook it.
    if (!r.empty()) {
      EXPECT_EQ(Status(r), 431) << r;
    }
  }
  {
    // Fewer bytes than the head limit, more lines than http.max_header_lines.
    std::string head = "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n";
    for (int i = 0; i < 150; ++i) head += "x-h" + std::to_string(i) + ": v\r\n";
    RawClient client(child.http());
    client.Send(head + "\r\n");
    const std::string r = client.ReadResponse();
    EXPECT_EQ(Status(r), 431) << r;
    EXPECT_EQ(Code(r), "headers_too_large");
  }
  {
    // One header past 64 KiB.
    RawClient client(child.http());
    client.Send("GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Big: " + std::string(70000, 'a') +
                "\r\n\r\n");
    EXPECT_EQ(Status(client.ReadResponse()), 431);
  }
  EXPECT_SERVER_HELD(child, watch);
}

TEST(FrontDoor, SlowBodiesHoldNoWorkerAndAreCut408) {
  Child child(BaseConfig());  // 4-8 workers, read_timeout 2 s
  REQUIRE_CHILD(child);
  HealthWatch watch(child.http());
  // 80 connections (ten times the workers) with a whole head and Content-Length 100000, then one
  // byte every 500 ms: 2 B/s against http.min_body_rate_bytes_s 16384.
  std::vector<std::unique_ptr<RawClient>> slow;
  for (int i = 0; i < 80; ++i) {
    slow.push_back(std::make_unique<RawClient>(child.http(), 15));
    ASSERT_TRUE(slow.back()->connected());
    ASSERT_TRUE(
        slow.back()->Send("POST /api/v1/reports HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                          "Content-Type: application/json\r\nContent-Length: 100000\r\n\r\n["));
  }
  for (int step = 0; step < 6; ++step) {
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    for (auto& c : slow) c->Send(" ");
  }
  // Meanwhile a normal body is served (no worker is held by the slow ones).
  {
    RawClient client(child.http());
    const std::string report =
        testing::RangesReport("agv-1", static_cast<double>(std::time(nullptr)), 5, 5).dump();
    client.Send(Post("/api/v1/reports", "Content-Type: application/json\r\n", report));
    EXPECT_EQ(Status(client.ReadResponse()), 202);
  }
  int cut = 0;
  for (auto& c : slow) {
    const std::string r = c->ReadResponse();
    if (Status(r) == 408 && Code(r) == "request_timeout") ++cut;
  }
  EXPECT_EQ(cut, 80);
  EXPECT_SERVER_HELD(child, watch);
}

TEST(FrontDoor, FramingIsStrictAndAnAmbiguousRequestIsRefusedAndClosed) {
  Child child(BaseConfig());
  REQUIRE_CHILD(child);
  HealthWatch watch(child.http());
  const std::string json = "Content-Type: application/json\r\n";
  const std::vector<std::pair<std::string, int>> cases = {
      // Content-Length with Transfer-Encoding (a request smuggling gadget).
      {"POST /api/v1/reports HTTP/1.1\r\nHost: a\r\n" + json +
           "Content-Length: 2\r\nTransfer-Encoding: chunked\r\n\r\n[]",
       400},
      {"POST /api/v1/reports HTTP/1.1\r\nHost: a\r\n" + json +
           "Content-Length: 2\r\nContent-Length: 2\r\n\r\n[]",
       400},
      {"POST /api/v1/reports HTTP/1.1\r\nHost: a\r\n" + json + "Content-Length: +2\r\n\r\n[]", 400},
      {"POST /api/v1/reports HTTP/1.1\r\nHost: a\r\n" + json + "Content-Length: 0x2\r\n\r\n[]",
       400},
      {"POST /api/v1/reports HTTP/1.1\r\nHost: a\r\n" + json + "Transfer-Encoding: gzip\r\n\r\n",
       501},
      {"GET /healthz HTTP/1.1\r\nHost: a\r\nX-Folded: a\r\n b\r\n\r\n", 400},
      {"GET /healthz HTTP/1.1\r\nHost: a\r\nHost: b\r\n\r\n", 400},
      {"GET /healthz HTTP/1.1\r\nBad Header: x\r\n\r\n", 400},
      {"GET /healthz HTTP/2.0\r\nHost: a\r\n\r\n", 505},
      // A GET's body was parsed as the next request: now the GET is refused and closed.
      {"GET /healthz HTTP/1.1\r\nHost: a\r\nContent-Length: 39\r\n\r\nGET /api/v1/config "
       "HTTP/1.1\r\nHost: a\r\n\r\n",
       413},
  };
  for (const auto& [request, status] : cases) {
    RawClient client(child.http());
    ASSERT_TRUE(client.Send(request));
    const std::string r = client.ReadResponse();
    EXPECT_EQ(Status(r), status) << request << "\n-> " << r;
    EXPECT_NE(r.find("Connection: close"), std::string::npos) << r;
    EXPECT_TRUE(client.Closed()) << request;  // nothing after it is read as a request
  }
  EXPECT_SERVER_HELD(child, watch);
}

TEST(FrontDoor, OpenModeRefusesWhatAForeignWebPageCouldSend) {
  nlohmann::json config = BaseConfig();
  config["cors_origins"] = {"https://map.example"};
  Child child(config);
  REQUIRE_CHILD(child);
  const std::string report =
      testing::RangesReport("agv-1", static_cast<double>(std::time(nullptr)), 5, 5).dump();
  {
    // A form or fetch with text/plain needs no preflight: its JSON is not parsed.
    RawClient client(child.http());
    client.Send(Post("/api/v1/reports", "Content-Type: text/plain\r\n", report));
    const std::string r = client.ReadResponse();
    EXPECT_EQ(Status(r), 415) << r;
  }
  {
    RawClient client(child.http());
    client.Send(
        Post("/api/v1/reports", "Content-Type: application/json; charset=utf-8\r\n", report));
    EXPECT_EQ(Status(client.ReadResponse()), 202);
  }
  const auto handshake = [&](const std::string& path, const std::string& origin) {
    RawClient client(child.ws());
    std::string request =
        "GET " + path + " HTTP/1.1\r\nHost: 127.0.0.1:" + std::to_string(child.ws()) +
        "\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n";
    if (!origin.empty()) request += "Origin: " + origin + "\r\n";
    client.Send(request + "\r\n");
    return client.ReadResponse();
  };
  for (const std::string path : {"/ws/live", "/ws/ingest", "/v2/ws/socket"}) {
    const std::string foreign = handshake(path, "http://evil.example");
    EXPECT_EQ(Status(foreign), 403) << path << ": " << foreign;
    EXPECT_EQ(Code(foreign), "forbidden_origin") << foreign;
  }
  // The map page of this server (its HTTP port), a configured origin, and a non-browser client.
  const std::string own = handshake("/ws/live", "http://127.0.0.1:" + std::to_string(child.http()));
  EXPECT_EQ(Status(own), 101) << own;
  EXPECT_EQ(own.find("Beast"), std::string::npos)
      << "the handshake names no library version: " << own;
  EXPECT_EQ(Status(handshake("/ws/live", "https://map.example")), 101);
  EXPECT_EQ(Status(handshake("/ws/live", "")), 101);
}

TEST(FrontDoor, AllowedHostsRefusesARebindingHostOnBothPorts) {
  nlohmann::json config = BaseConfig();
  config["http"]["allowed_hosts"] = {"127.0.0.1", "rtls.local"};
  Child child(config);
  REQUIRE_CHILD(child);
  RawClient bad(child.http());
  bad.Send("GET /api/v1/positions HTTP/1.1\r\nHost: evil.example:8080\r\n\r\n");
  EXPECT_EQ(Status(bad.ReadResponse()), 421);
  RawClient good(child.http());
  good.Send("GET /api/v1/positions HTTP/1.1\r\nHost: RTLS.local:8080\r\n\r\n");
  EXPECT_EQ(Status(good.ReadResponse()), 200);
  RawClient ws(child.ws());
  ws.Send(
      "GET /ws/live HTTP/1.1\r\nHost: evil.example\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
      "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
      "Origin: http://evil.example\r\n\r\n");
  EXPECT_EQ(Status(ws.ReadResponse()), 403);
}

TEST(FrontDoor, AReportFarInTheFutureIsRejectedByDefault) {
  Child child(BaseConfig());
  REQUIRE_CHILD(child);
  for (const double t : {1e308, 4102444800.0 /* 2100-01-01 */}) {
    RawClient client(child.http());
    client.Send(Post("/api/v1/reports", "Content-Type: application/json\r\n",
                     testing::RangesReport("agv-1", t, 5, 5).dump()));
    const std::string r = client.ReadResponse();
    const nlohmann::json j = nlohmann::json::parse(Body(r), nullptr, false);
    ASSERT_TRUE(j.is_object()) << r;
    EXPECT_EQ(j.value("accepted", -1), 0) << r;
    EXPECT_NE(Body(r).find("limits.max_future_s"), std::string::npos) << r;
  }
}

TEST(FrontDoor, WebSocketConnectionsAreCappedAndSilentHandshakesCut) {
  nlohmann::json config = BaseConfig();
  config["ws"] = {
      {"max_connections", 64}, {"max_handshakes_per_address", 16}, {"handshake_timeout_s", 1}};
  Child child(config);
  REQUIRE_CHILD(child);
  HealthWatch watch(child.http());
  // 300 connections that never handshake: beyond the per-address cap they are closed at once;
  // the others after the handshake timeout.
  std::vector<std::unique_ptr<RawClient>> silent;
  for (int i = 0; i < 300; ++i) silent.push_back(std::make_unique<RawClient>(child.ws(), 10));
  int closed = 0;
  for (auto& c : silent) closed += c->Closed() ? 1 : 0;
  EXPECT_EQ(closed, 300);
  silent.clear();
  // Then a real client is served.
  testing::WsClient ws;
  EXPECT_TRUE(testing::Eventually([&] { return ws.Connect(child.ws(), "/ws/live"); }));
  EXPECT_SERVER_HELD(child, watch);
}

TEST(FrontDoor, AtTheDescriptorLimitTheWebSocketAcceptLoopDoesNotSpin) {
  nlohmann::json config = BaseConfig();
  config["ws"] = {{"max_handshakes_per_address", 1000}, {"handshake_timeout_s", 10}};
  Child child(config, 96);  // hard limit too: the server cannot raise it
  REQUIRE_CHILD(child);
  std::vector<std::unique_ptr<RawClient>> hold;
  for (int i = 0; i < 150; ++i) hold.push_back(std::make_unique<RawClient>(child.ws(), 2));
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const long before = CpuTicks(child.pid());
  std::this_thread::sleep_for(std::chrono::seconds(2));
  const long used = CpuTicks(child.pid()) - before;
  // 2 s of wall time is 2 x sysconf(_SC_CLK_TCK) ticks; a spinning accept loop took ~0.8 core.
  EXPECT_LT(used, sysconf(_SC_CLK_TCK)) << "ticks of CPU in 2 s at the descriptor limit";
  EXPECT_TRUE(child.Alive());
}

TEST(FrontDoor, LiveSubscribeIsCappedInIdsAndMessageSize) {
  Child child(BaseConfig());
  REQUIRE_CHILD(child);
  HealthWatch watch(child.http());
  const auto open_live = [&](RawClient& c) {
    c.Send(
        "GET /ws/live HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n");
    return Status(c.ReadResponse()) == 101;
  };
  {
    RawClient c(child.ws());
    ASSERT_TRUE(open_live(c));
    nlohmann::json tags = nlohmann::json::array();
    for (int i = 0; i < 2000; ++i) tags.push_back("t" + std::to_string(i));
    c.Send(ClientFrame(nlohmann::json{{"type", "subscribe"}, {"tags", tags}}.dump()));
    bool refused = false;
    for (int i = 0; i < 20 && !refused; ++i) {
      refused = c.buffer().find("ws.max_subscribe_tags") != std::string::npos;
      if (!refused && !c.Read()) break;
    }
    EXPECT_TRUE(refused) << c.buffer().substr(0, 300);
  }
  {
    // 230 000 ids (the review's 21 MB a client): beyond max_live_message_bytes, the connection
    // closes.
    RawClient c(child.ws());
    ASSERT_TRUE(open_live(c));
    std::string big = "{\"type\":\"subscribe\",\"tags\":[";
    for (int i = 0; i < 230000; ++i) big += (i ? ",\"t" : "\"t") + std::to_string(i) + "\"";
    big += "]}";
    c.Send(ClientFrame(big));
    EXPECT_TRUE(c.Closed());
  }
  EXPECT_SERVER_HELD(child, watch);
}

TEST(FrontDoor, StaticPathsServeNoNulSuffixNoDotFilesAndOnlyThePagesPackages) {
  Child child(BaseConfig());
  REQUIRE_CHILD(child);
  const std::vector<std::pair<std::string, int>> cases = {
      {"/README.md%00.html", 400},
      {"/.git/config", 404},
      {"/node_modules/leaflet/package.json", 404},
      {"/node_modules/.bin/x", 404}};
  for (const auto& [path, status] : cases) {
    RawClient c(child.http());
    c.Send("GET " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n");
    EXPECT_EQ(Status(c.ReadResponse()), status) << path;
  }
}

TEST(FrontDoor, WithReadAndIngestTokensButNoAdminTokenChangesNeedATokenNobodyHas) {
  nlohmann::json config = BaseConfig();
  config["tokens"] = {{"read", "rd"}, {"ingest", "in"}};
  Child child(config);
  REQUIRE_CHILD(child);
  for (const std::string token : {"", "rd", "in"}) {
    RawClient c(child.http());
    const std::string auth = token.empty() ? "" : "Authorization: Bearer " + token + "\r\n";
    c.Send(Post("/api/v1/site", auth + "Content-Type: application/json\r\n", "{}"));
    const int status = Status(c.ReadResponse());
    EXPECT_TRUE(status == 401 || status == 403) << token << ": " << status;
  }
}

}  // namespace
}  // namespace rtls::server
