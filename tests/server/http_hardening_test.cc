// The REST side under hostile or careless clients (issue #7): idle keep-alive connections beyond
// the worker count, slowloris clients, the connection cap, CORS, query validation and static
// files. Real server in-process, raw loopback sockets where httplib's client would be too polite.
#include <sys/stat.h>

#include <atomic>
#include <fstream>

#include "raw_client.h"
#include "test_harness.h"

namespace rtls::server {
namespace {

using nlohmann::json;
using testing::Eventually;
using testing::RawClient;
using testing::TestServer;

int StatusOf(const std::string& response) {
  if (response.rfind("HTTP/1.1 ", 0) != 0) return 0;
  return std::atoi(response.c_str() + 9);
}

std::string BodyOf(const std::string& response) {
  const std::size_t p = response.find("\r\n\r\n");
  return p == std::string::npos ? "" : response.substr(p + 4);
}

const std::string kHealthz = "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";

TEST(HttpHardening, IdleKeepAliveConnectionsBeyondTheWorkersDoNotStarveANewRequest) {
  Settings settings;
  settings.http.threads = 4;
  settings.http.max_threads = 4;  // no growth: the idle connections must not hold workers at all
  settings.http.keep_alive_timeout_s = 30;
  TestServer server(settings);
  std::vector<std::unique_ptr<RawClient>> idle;
  for (int i = 0; i < 12; ++i) {
    idle.push_back(std::make_unique<RawClient>(server.http_port()));
    ASSERT_TRUE(idle.back()->connected());
    ASSERT_TRUE(idle.back()->Send(kHealthz));
    ASSERT_EQ(StatusOf(idle.back()->ReadResponse()), 200) << i;
  }
  // 12 idle keep-alive connections, 4 workers. With httplib's own loop each idle connection held
  // a worker until keep_alive_timeout (30 s here), longer than the client waits: the request
  // below could only be answered by a worker no idle connection holds.
  auto client = server.Client();
  client->set_connection_timeout(10, 0);
  client->set_read_timeout(10, 0);
  const auto answer = client->Get("/api/v1/positions");
  ASSERT_TRUE(answer) << "no answer: the idle keep-alive connections starved the workers";
  EXPECT_EQ(answer->status, 200);
  // ... while every idle connection is still open and still served.
  for (std::size_t i = 0; i < idle.size(); ++i) {
    EXPECT_FALSE(idle[i]->ClosedNow()) << i;
    ASSERT_TRUE(idle[i]->Send(kHealthz));
    EXPECT_EQ(StatusOf(idle[i]->ReadResponse()), 200) << i;
  }
}

TEST(HttpHardening, ASlowlorisHeadIsCutAfterTheReadTimeoutWhileOthersAreServed) {
  Settings settings;
  settings.http.threads = 1;
  settings.http.max_threads = 1;  // one worker: a slow client must not hold it
  settings.http.read_timeout_s = 1;
  TestServer server(settings);

  std::atomic<bool> done{false};
  std::atomic<int> served{0};
  std::atomic<int> failed{0};
  std::thread others([&] {
    while (!done) {
      auto client = server.Client();
      const auto r = client->Get("/healthz");
      if (r && r->status == 200) {
        ++served;
      } else {
        ++failed;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  });

  // One header byte every 100 ms of an endless header: 60 bytes would take 6 s, six times the
  // read timeout. httplib's own per-read timeout never cut this client.
  RawClient slow(server.http_port());
  ASSERT_TRUE(slow.connected());
  ASSERT_TRUE(slow.Send("GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: "));
  bool cut = false;
  int sent = 0;
  for (; sent < 60 && !cut; ++sent) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    cut = slow.ClosedNow() || !slow.Send("a");
  }
  // A client that connects and sends nothing is cut as well.
  RawClient silent(server.http_port());
  ASSERT_TRUE(silent.connected());
  const bool silent_cut = silent.ClosedByServer();
  done = true;
  others.join();
  EXPECT_TRUE(cut) << "still open after " << sent << " bytes at 100 ms";
  EXPECT_TRUE(silent_cut);
  EXPECT_GT(served.load(), 0);
  EXPECT_EQ(failed.load(), 0) << "requests failed while the slow client trickled";
  auto client = server.Client();
  const auto metrics = client->Get("/metrics");
  ASSERT_TRUE(metrics);
  const std::size_t at = metrics->body.find("\nrtls_http_read_timeouts_total ");
  ASSERT_NE(at, std::string::npos) << metrics->body;
  EXPECT_GE(std::atof(metrics->body.c_str() + at + 31), 2.0);  // the slow one and the silent one
}

TEST(HttpHardening, BeyondMaxConnectionsTheOldestIdleIsClosedOrTheNewOneGets503) {
  Settings settings;
  settings.http.threads = 2;
  settings.http.max_connections = 2;
  settings.http.keep_alive_timeout_s = 30;
  settings.http.read_timeout_s = 30;
  TestServer server(settings);

  // Two idle keep-alive connections fill the cap; a third connection closes one of them (the
  // least recently used where it is idle already; on a loaded machine `first` may still be
  // finishing its answer then, so either may go) and is served.
  RawClient first(server.http_port());
  ASSERT_TRUE(first.Send(kHealthz));
  ASSERT_EQ(StatusOf(first.ReadResponse()), 200);
  RawClient second(server.http_port());
  ASSERT_TRUE(second.Send(kHealthz));
  ASSERT_EQ(StatusOf(second.ReadResponse()), 200);
  {
    auto client = server.Client();
    const auto r = client->Get("/healthz");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
  }
  ASSERT_TRUE(Eventually([&] { return first.ClosedNow() || second.ClosedNow(); }));
  RawClient& kept = first.ClosedNow() ? second : first;
  EXPECT_FALSE(kept.ClosedNow());
  ASSERT_TRUE(kept.Send(kHealthz));
  EXPECT_EQ(StatusOf(kept.ReadResponse()), 200);

  // Two connections busy in a request (a body announced and not sent): none is idle, so a new
  // connection is answered 503 and closed. The server takes a connection on its own schedule (on a
  // loaded machine or under a sanitizer, well after the client's send), so each step waits for it,
  // read on `kept`'s own connection: first only `kept` open (the client's closed one counted off),
  // then busy1 held beside it, then busy2 taking `kept`'s place, the only idle one.
  const auto open_connections = [&kept] {
    if (!kept.Send("GET /metrics HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")) return -1.0;
    const std::string body = BodyOf(kept.ReadResponse());
    const std::string key = "\nrtls_http_connections_open ";
    const std::size_t at = body.find(key);
    return at == std::string::npos ? -1.0 : std::atof(body.c_str() + at + key.size());
  };
  ASSERT_TRUE(Eventually([&] { return open_connections() == 1.0; }));
  const std::string post =
      "POST /api/v1/reports HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
      "Content-Length: 1000\r\n\r\n[";
  RawClient busy1(server.http_port());
  ASSERT_TRUE(busy1.Send(post));
  ASSERT_TRUE(Eventually([&] { return open_connections() == 2.0; }));
  // `kept` parks again only some time after its answer left: a busy2 arriving before that finds
  // nothing idle and is refused (an answer waiting on it), so it comes again.
  std::unique_ptr<RawClient> busy2;
  ASSERT_TRUE(Eventually([&] {
    busy2 = std::make_unique<RawClient>(server.http_port());
    if (!busy2->Send(post)) return false;
    Eventually([&] { return kept.ClosedNow() || busy2->ReadableNow(); });
    return kept.ClosedNow();
  })) << "busy2 did not close the idle connection";
  std::string refused;
  ASSERT_TRUE(Eventually([&] {
    RawClient probe(server.http_port());
    if (!probe.Send(kHealthz)) return false;
    refused = probe.ReadResponse();
    return StatusOf(refused) == 503;
  })) << refused;
  const json error = json::parse(BodyOf(refused), nullptr, false);
  EXPECT_EQ(error.value("code", ""), "too_many_connections") << refused;
  EXPECT_NE(refused.find("Retry-After:"), std::string::npos);
  // The busy ones finish (the client gives up); then new connections are served again.
  busy1.Send(std::string(999, ' '));
  EXPECT_EQ(StatusOf(busy1.ReadResponse()), 400);  // "[" and spaces: not JSON
  EXPECT_TRUE(Eventually([&] {
    auto client = server.Client();
    const auto r = client->Get("/healthz");
    return r && r->status == 200;
  }));
}

TEST(HttpHardening, CorsIsOffByDefault) {
  TestServer server;
  auto client = server.Client();
  const httplib::Headers origin = {{"Origin", "http://elsewhere.example"},
                                   {"Access-Control-Request-Method", "POST"}};
  const auto get = client->Get("/api/v1/site", origin);
  ASSERT_TRUE(get);
  EXPECT_EQ(get->status, 200);
  const auto preflight = client->Options("/api/v1/reports", origin);
  ASSERT_TRUE(preflight);
  for (const auto* r : {&get.value(), &preflight.value()}) {
    for (const auto& [name, value] : r->headers) {
      EXPECT_NE(name.rfind("Access-Control-", 0), 0u) << name << ": " << value;
    }
  }
}

TEST(HttpHardening, CorsAllowsTheConfiguredOriginsAndAnswersPreflights) {
  Settings settings;
  settings.cors_origins = {"https://map.example"};
  settings.tokens.ingest = "in-token";
  TestServer server(settings);
  auto client = server.Client();
  const httplib::Headers allowed = {
      {"Origin", "https://map.example"},
      {"Access-Control-Request-Method", "POST"},
      {"Access-Control-Request-Headers", "authorization, content-type"}};
  // The preflight needs no token (browsers send none) and names what the real request may use.
  const auto preflight = client->Options("/api/v1/reports", allowed);
  ASSERT_TRUE(preflight);
  EXPECT_EQ(preflight->status, 204);
  EXPECT_EQ(preflight->get_header_value("Access-Control-Allow-Origin"), "https://map.example");
  EXPECT_NE(preflight->get_header_value("Access-Control-Allow-Methods").find("POST"),
            std::string::npos);
  EXPECT_NE(preflight->get_header_value("Access-Control-Allow-Headers").find("Authorization"),
            std::string::npos);
  // The real request carries the origin back, an error answer too (so the page can read it).
  const auto denied = client->Post("/api/v1/reports", allowed, "[]", "application/json");
  ASSERT_TRUE(denied);
  EXPECT_EQ(denied->status, 401);
  EXPECT_EQ(denied->get_header_value("Access-Control-Allow-Origin"), "https://map.example");
  EXPECT_EQ(denied->get_header_value("Vary"), "Origin");
  // Another origin gets nothing.
  const auto other = client->Options("/api/v1/reports", {{"Origin", "https://evil.example"}});
  ASSERT_TRUE(other);
  EXPECT_FALSE(other->has_header("Access-Control-Allow-Origin"));
  EXPECT_FALSE(other->has_header("Access-Control-Allow-Methods"));

  Settings any;
  any.cors_origins = {"*"};
  TestServer open(any);
  auto open_client = open.Client();
  const auto r = open_client->Get("/api/v1/site", {{"Origin", "https://whoever.example"}});
  ASSERT_TRUE(r);
  EXPECT_EQ(r->get_header_value("Access-Control-Allow-Origin"), "*");
}

TEST(HttpHardening, EveryBadQueryParameterIs400NamingIt) {
  TestServer server;
  auto client = server.Client();
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"/api/v1/tags/agv-1/track?from=1e999", "from"},
      {"/api/v1/tags/agv-1/track?to=nan", "to"},
      {"/api/v1/tags/agv-1/track?from=%2B5", "from"},
      {"/api/v1/tags/agv-1/track?from=10&to=5", "from"},
      {"/api/v1/tags/agv-1/track?limit=-1", "limit"},
      {"/api/v1/tags/agv-1/track?limit=1.5", "limit"},
      {"/api/v1/tags/agv-1/track?limit=1&limit=2", "limit"},
      {"/api/v1/tags/agv-1/track?limits=1", "limits"},
      {"/api/v1/export?format=xml", "format"},
      {"/api/v1/export?tags=a,%20b", "tags"},
      {"/api/v1/export?tags=", "tags"},
      {"/api/v1/export?tags=a&smoothed=true", "smoothed"},
      {"/api/v1/export?from=x", "from"},
  };
  for (const auto& [path, param] : cases) {
    const auto r = client->Get(path.c_str());
    ASSERT_TRUE(r) << path;
    EXPECT_EQ(r->status, 400) << path << " " << r->body;
    const json j = json::parse(r->body, nullptr, false);
    ASSERT_TRUE(j.is_object()) << r->body;
    EXPECT_EQ(j.value("code", ""), "bad_parameter") << path;
    EXPECT_EQ(j.value("param", ""), param) << path;
    EXPECT_EQ(j.value("error", "").rfind(param + ": ", 0), 0u) << r->body;
  }
  const auto ok = client->Get("/api/v1/tags/agv-1/track?from=0&to=1.7e+10&limit=5&_=123");
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 200) << ok->body;
}

TEST(HttpHardening, StaticFilesRefuseEveryFormOfTraversal) {
  testing::TempDir probe;  // the web root and a secret file beside it
  const std::string root = probe.path() + "/web";
  ASSERT_EQ(::mkdir(root.c_str(), 0755), 0);
  ASSERT_EQ(::mkdir((root + "/sub").c_str(), 0755), 0);
  std::ofstream(root + "/index.html") << "<!doctype html><title>map</title>";
  std::ofstream(root + "/sub/app.mjs") << "export const x = 1;";
  std::ofstream(root + "/style.css") << "body{}";
  std::ofstream(probe.path() + "/secret.txt") << "SECRET";
  Settings settings;
  settings.web_root = root;
  TestServer server(settings);

  const std::vector<std::pair<std::string, std::string>> types = {
      {"/", "text/html"},
      {"/index.html", "text/html"},
      {"/sub/app.mjs", "text/javascript"},
      {"/style.css", "text/css"}};
  for (const auto& [path, type] : types) {
    RawClient c(server.http_port());
    ASSERT_TRUE(c.Send("GET " + path + " HTTP/1.1\r\nHost: x\r\n\r\n"));
    const std::string r = c.ReadResponse();
    EXPECT_EQ(StatusOf(r), 200) << path;
    EXPECT_NE(r.find("Content-Type: " + type), std::string::npos) << path << "\n" << r;
    EXPECT_NE(r.find("X-Content-Type-Options: nosniff"), std::string::npos) << path;
  }
  // Sent raw: httplib's client would normalise some of these before sending.
  const std::vector<std::string> attacks = {"/../secret.txt",
                                            "/%2e%2e/secret.txt",
                                            "/%2E%2E/secret.txt",
                                            "/sub/../../secret.txt",
                                            "/sub/%2e%2e/%2e%2e/secret.txt",
                                            "/..%2fsecret.txt",
                                            "/..%5csecret.txt",
                                            "/..\\secret.txt",
                                            "/sub\\..\\..\\secret.txt",
                                            "//etc/passwd",
                                            "/%2fetc/passwd",
                                            "/" + probe.path() + "/secret.txt",
                                            "/%00../secret.txt",
                                            "/.%2e/secret.txt"};
  for (const std::string& path : attacks) {
    RawClient c(server.http_port());
    ASSERT_TRUE(c.Send("GET " + path + " HTTP/1.1\r\nHost: x\r\n\r\n"));
    const std::string r = c.ReadResponse();
    EXPECT_EQ(r.find("SECRET"), std::string::npos) << path << "\n" << r;
    EXPECT_EQ(r.find("root:"), std::string::npos) << path << "\n" << r;
    EXPECT_GE(StatusOf(r), 400) << path << "\n" << r;
  }
}

}  // namespace
}  // namespace rtls::server
