// Hardening II's remainder against the real binary (issue #19): the page's cookie login, an ingest
// flood on /ws/ingest beside a live client, ingest bodies counted before their DOM is built, the
// workers' track buffers after a burst, and slow-reading export clients. Each starts the built
// rtls-server as a child (probe_child.h) and asserts answers and memory bounds, never a time.
#include <gtest/gtest.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "probe_child.h"

namespace rtls::server {
namespace {

using namespace probe;  // NOLINT: the probes' helpers (probe_child.h)
using testing::RawClient;

// One request on a fresh connection; the whole response ("" when none came).
std::string Request(int port, const std::string& request) {
  RawClient c(port, 20);
  if (!c.connected() || !c.Send(request)) return "";
  return c.ReadResponse();
}

std::string Get(int port, const std::string& target, const std::string& headers = "") {
  return Request(port, "GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\n" + headers +
                           "Connection: close\r\n\r\n");
}

// The value of header `name` (case as the server writes it) in a response; "" when absent.
std::string Header(const std::string& response, const std::string& name) {
  const std::size_t end = response.find("\r\n\r\n");
  const std::size_t at = response.find("\r\n" + name + ": ");
  if (at == std::string::npos || at > end) return "";
  const std::size_t start = at + name.size() + 4;
  return response.substr(start, response.find("\r\n", start) - start);
}

// A /ws/live or /ws/ingest handshake with `headers`; its HTTP status.
int Handshake(int ws_port, const std::string& target, const std::string& headers) {
  RawClient c(ws_port);
  c.Send("GET " + target + " HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n" +
         "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n" +
         "Sec-WebSocket-Version: 13\r\n" + headers + "\r\n");
  return Status(c.ReadResponse());
}

double Now() { return static_cast<double>(std::time(nullptr)); }

// The value of a /metrics sample without labels; -1 when absent.
double Metric(int port, const std::string& name) {
  const std::string body = Body(Get(port, "/metrics"));
  const std::size_t at = body.find("\n" + name + " ");
  if (at == std::string::npos) return -1;
  return std::atof(body.c_str() + at + name.size() + 2);
}

// `n` ranges reports of `tag` 0.1 s apart, ending now, posted in bodies of 5000 (503s retried);
// then waits until the store has committed them.
void IngestTrack(const Child& child, const std::string& tag, int n) {
  const double t0 = Now() - n * 0.1;
  for (int i = 0; i < n;) {
    std::string body = "[";
    const int end = std::min(n, i + 5000);
    for (int k = i; k < end; ++k) {
      if (k > i) body += ",";
      const double a = k * 0.01;
      body += testing::RangesReport(tag, t0 + k * 0.1, 10 + 5 * std::cos(a), 10 + 5 * std::sin(a))
                  .dump();
    }
    body += "]";
    const std::string r =
        Request(child.http(), Post("/api/v1/reports", "Content-Type: application/json\r\n", body));
    if (Status(r) == 503) {
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
      continue;
    }
    ASSERT_EQ(Status(r), 202) << r.substr(0, 300);
    i = end;
  }
  EXPECT_TRUE(testing::Eventually(
      [&] { return Metric(child.http(), "rtls_db_fixes_written_total") >= n * 0.95; },
      std::chrono::seconds(60)))
      << "fixes written: " << Metric(child.http(), "rtls_db_fixes_written_total");
}

// ---- 1. The page's login: a cookie for reads ---------------------------------------------------

TEST(Login, TheCookieStandsInForTheReadTokenOnReadsAndTheLiveFeedOnly) {
  nlohmann::json config = BaseConfig();
  config["tokens"] = {{"read", "rd"}, {"ingest", "in"}, {"admin", "ad"}};
  Child child(config);
  REQUIRE_CHILD(child);
  const int http = child.http();
  const auto login = [&](const std::string& body, const std::string& type = "application/json") {
    return Request(http, Post("/api/v1/login", "Content-Type: " + type + "\r\n", body));
  };
  // Without a token or cookie a read is 401 (what makes the page show its login form).
  EXPECT_EQ(Status(Get(http, "/api/v1/positions")), 401);
  // Bad logins: each names why, and sets no cookie.
  for (const auto& [body, status] : std::vector<std::pair<std::string, int>>{
           {R"({"token":"wrong"})", 401},
           {R"({"token":""})", 401},
           {R"({"token":"in"})", 403},  // the ingest token grants no reads
           {R"({"tok":"rd"})", 400},
           {"[]", 400}}) {
    const std::string r = login(body);
    EXPECT_EQ(Status(r), status) << body << " -> " << r;
    EXPECT_EQ(Header(r, "Set-Cookie"), "") << body;
  }
  EXPECT_EQ(Status(login(R"({"token":"rd"})", "text/plain")), 415);  // no cross-site form login
  // The read token: an HttpOnly, SameSite=Strict cookie for the whole site.
  const std::string ok = login(R"({"token":"rd"})");
  ASSERT_EQ(Status(ok), 200) << ok;
  const std::string set = Header(ok, "Set-Cookie");
  EXPECT_EQ(set.rfind("rtls_token=rd;", 0), 0u) << set;
  EXPECT_NE(set.find("HttpOnly"), std::string::npos) << set;
  EXPECT_NE(set.find("SameSite=Strict"), std::string::npos) << set;
  EXPECT_NE(set.find("Path=/"), std::string::npos) << set;
  EXPECT_EQ(nlohmann::json::parse(Body(ok)).value("login", ""), "cookie");
  const std::string cookie = "Cookie: theme=dark; rtls_token=rd\r\n";
  // Reads with the cookie: REST, /metrics and the live feed.
  EXPECT_EQ(Status(Get(http, "/api/v1/positions", cookie)), 200);
  EXPECT_EQ(Status(Get(http, "/api/v1/site", cookie)), 200);
  EXPECT_EQ(Status(Get(http, "/metrics", cookie)), 200);
  EXPECT_EQ(Status(Get(http, "/api/v1/positions", "Cookie: rtls_token=wrong\r\n")), 401);
  EXPECT_EQ(Handshake(child.ws(), "/ws/live", cookie), 101);
  EXPECT_EQ(Handshake(child.ws(), "/ws/live", ""), 401);
  // Not for ingest or admin access, whatever token the cookie holds.
  const std::string report = testing::RangesReport("agv-1", Now(), 5, 5).dump();
  EXPECT_EQ(Status(Request(http, Post("/api/v1/reports",
                                      cookie + "Content-Type: application/json\r\n", report))),
            401);
  EXPECT_EQ(Handshake(child.ws(), "/ws/ingest", cookie), 401);
  const std::string admin = login(R"({"token":"ad"})");
  ASSERT_EQ(Status(admin), 200);
  EXPECT_EQ(Status(Request(http,
                           "PUT /api/v1/site HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                           "Cookie: rtls_token=ad\r\nContent-Type: application/json\r\n"
                           "Content-Length: 2\r\n\r\n{}")),
            401);
  // Tokens work as before (CONTRACT.md section 6).
  EXPECT_EQ(Status(Get(http, "/api/v1/positions", "Authorization: Bearer rd\r\n")), 200);
  EXPECT_EQ(Handshake(child.ws(), "/ws/live?token=rd", ""), 101);
  EXPECT_EQ(Status(Request(http, Post("/api/v1/reports",
                                      "Authorization: Bearer in\r\nContent-Type: "
                                      "application/json\r\n",
                                      report))),
            202);
  // The logout clears the cookie.
  const std::string out =
      Request(http, Post("/api/v1/logout", "Content-Type: application/json\r\n", "{}"));
  EXPECT_EQ(Status(out), 200) << out;
  const std::string cleared = Header(out, "Set-Cookie");
  EXPECT_EQ(cleared.rfind("rtls_token=;", 0), 0u) << cleared;
  EXPECT_NE(cleared.find("Max-Age=0"), std::string::npos) << cleared;
  // Behind a TLS proxy the cookie is Secure.
  const std::string tls = Request(http, Post("/api/v1/login",
                                             "X-Forwarded-Proto: https\r\nContent-Type: "
                                             "application/json\r\n",
                                             R"({"token":"rd"})"));
  EXPECT_NE(Header(tls, "Set-Cookie").find("; Secure"), std::string::npos) << tls;
}

TEST(Login, InOpenModeTheLoginSetsNoCookie) {
  Child child(BaseConfig());
  REQUIRE_CHILD(child);
  const std::string r =
      Request(child.http(),
              Post("/api/v1/login", "Content-Type: application/json\r\n", R"({"token":"x"})"));
  EXPECT_EQ(Status(r), 200) << r;
  EXPECT_EQ(Header(r, "Set-Cookie"), "");
  EXPECT_EQ(nlohmann::json::parse(Body(r)).value("login", ""), "open");
}

// ---- 2. /ws/ingest decoding off the io thread ---------------------------------------------------

TEST(FrontDoor, ALiveClientSurvivesAnIngestFloodOnTheWebSocketPort) {
  Child child(BaseConfig());  // a live client may queue ws.send_queue_bytes, 8 MiB
  REQUIRE_CHILD(child);
  HealthWatch watch(child.http());
  // The live client reads everything as it comes, on a raw socket (a read timeout closes nothing).
  RawClient live(child.ws(), 1);
  ASSERT_TRUE(live.Send(
      "GET /ws/live HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
      "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"));
  ASSERT_EQ(Status(live.ReadResponse()), 101);
  std::atomic<bool> stop{false};
  std::atomic<bool> live_closed{false};
  std::atomic<long> live_bytes{0};
  std::thread reader([&] {
    char buf[65536];
    while (!stop) {
      const ssize_t n = ::recv(live.fd(), buf, sizeof(buf), 0);
      if (n > 0) {
        live_bytes += n;
      } else if (n == 0 || (errno != EAGAIN && errno != EWOULDBLOCK && errno != EINTR)) {
        live_closed = true;
        break;
      }
    }
  });
  // Four ingest clients, each sending frames of 8000 reports as fast as the server answers them.
  // An unknown object member in each report takes the DOM path (the slow decoder).
  std::atomic<long> answered{0};
  std::vector<std::thread> flood;
  for (int c = 0; c < 4; ++c) {
    flood.emplace_back([&, c] {
      testing::WsClient ingest;
      if (!ingest.Connect(child.ws(), "/ws/ingest")) return;
      for (int frame = 0; frame < 12; ++frame) {
        std::string body = "[";
        const double t = Now() - 60 + frame;
        for (int k = 0; k < 8000; ++k) {
          nlohmann::json r = testing::RangesReport("flood-" + std::to_string(c * 100 + k % 100),
                                                   t + k * 1e-4, 5 + (k % 10), 5 + (k % 7));
          r["meta"] = {{"frame", frame}};
          if (k > 0) body += ",";
          body += r.dump();
        }
        body += "]";
        if (!ingest.Write(body) || !ingest.Read(std::chrono::seconds(30))) return;
        ++answered;
      }
    });
  }
  for (auto& t : flood) t.join();
  stop = true;
  reader.join();
  EXPECT_GT(answered.load(), 0);
  EXPECT_FALSE(live_closed.load()) << "the live client was dropped during the flood";
  // Still served: a subscribe is answered with its snapshot.
  live.buffer().clear();
  ASSERT_TRUE(live.Send(ClientFrame(R"({"type":"subscribe","tags":["flood-1"]})")));
  bool snapshot = false;
  for (int i = 0; i < 200 && !snapshot; ++i) {
    snapshot = live.buffer().find("\"snapshot\"") != std::string::npos;
    if (!snapshot && !live.Read() && live.ClosedNow()) break;
  }
  EXPECT_TRUE(snapshot) << "no snapshot after the flood";
  EXPECT_EQ(Metric(child.http(), "rtls_ws_dropped_slow_total"), 0);
  std::printf("[ figures  ] %ld ingest frames answered, %ld bytes of live messages read\n",
              answered.load(), live_bytes.load());
  EXPECT_SERVER_HELD(child, watch);
}

// ---- 3. Ingest bodies counted before the DOM ----------------------------------------------------

TEST(FrontDoor, AnIngestBodyIsCountedBeforeItsDomIsBuilt) {
  Child child(BaseConfig());
  REQUIRE_CHILD(child);
  HealthWatch watch(child.http());
  // 1.3 million `{}` (3.9 MB, under limits.max_body_bytes): cost ~170 MB as one DOM.
  std::string empties = "[";
  for (int i = 0; i < 1300000; ++i) empties += i ? ",{}" : "{}";
  empties += "]";
  const std::string many =
      Request(child.http(), Post("/api/v1/reports", "Content-Type: application/json\r\n", empties));
  EXPECT_EQ(Status(many), 413) << many;
  EXPECT_EQ(Code(many), "too_many_reports");
  EXPECT_NE(Body(many).find("limits.max_reports_per_body"), std::string::npos) << many;
  // The same inside one report: that report is rejected, naming the limit; the others count.
  const std::string good = testing::RangesReport("agv-1", Now(), 5, 5).dump();
  const std::string one = "[" + good + ",{\"type\":\"ranges\",\"x\":" + empties + "}]";
  const std::string r =
      Request(child.http(), Post("/api/v1/reports", "Content-Type: application/json\r\n", one));
  ASSERT_EQ(Status(r), 202) << r.substr(0, 300);
  const nlohmann::json j = nlohmann::json::parse(Body(r));
  EXPECT_EQ(j.value("accepted", -1), 1) << j;
  ASSERT_TRUE(j.contains("rejected") && j["rejected"].size() == 1) << j;
  EXPECT_NE(j["rejected"][0].dump().find("limits.max_values_per_report"), std::string::npos) << j;
  EXPECT_SERVER_HELD(child, watch);
}

// ---- 4. Track buffers after a burst
// --------------------------------------------------------------

TEST(FrontDoor, TrackBuffersAreGivenBackAfterABurstOfBigTracks) {
  if (kUnderAsan) GTEST_SKIP() << "RSS after frees is ASan's quarantine under ASan";
  // The default workers (16, up to 64).
  Child child(nlohmann::json{{"http", {{"read_timeout_s", 5}}}});
  REQUIRE_CHILD(child);
  IngestTrack(child, "agv-1", 20000);
  const std::string target =
      "/api/v1/tags/agv-1/track?from=0&to=" + std::to_string(static_cast<long>(Now()) + 1000) +
      "&limit=100000";
  const std::size_t one = Get(child.http(), target).size();
  ASSERT_GT(one, std::size_t{1} << 20) << "a track answer of a few MB";
  const long before_kb = ProcKb(child.pid(), "VmRSS:");
  std::atomic<int> ok{0};
  std::vector<std::thread> burst;
  for (int i = 0; i < 60; ++i) {
    burst.emplace_back([&] {
      if (Status(Get(child.http(), target)) == 200) ++ok;
    });
  }
  for (auto& t : burst) t.join();
  EXPECT_EQ(ok.load(), 60);
  const long peak_kb = ProcKb(child.pid(), "VmHWM:");
  // Each worker's buffer is freed once its answer is sent (on the server's schedule, after the
  // client has read it): wait for that, up to 10 s.
  long after_kb = 0;
  const bool back = testing::Eventually(
      [&] {
        after_kb = ProcKb(child.pid(), "VmRSS:");
        return after_kb - before_kb < 100 * 1024;
      },
      std::chrono::seconds(10));
  EXPECT_TRUE(back) << "RSS after the burst " << after_kb / 1024 << " MB, before "
                    << before_kb / 1024 << " MB";
  std::printf(
      "[ figures  ] 60 concurrent tracks of %zu bytes: RSS before %ld MB, peak %ld MB, after %ld "
      "MB\n",
      one, before_kb / 1024, peak_kb / 1024, after_kb / 1024);
}

// ---- 5. Slow-reading export clients
// --------------------------------------------------------------

// A client with a tiny receive buffer that sends `request` and then reads a few bytes now and
// then (Trickle), so that the server's writes to it crawl.
class SlowReader {
 public:
  SlowReader(int port, const std::string& request) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    const int small = 2048;
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &small, sizeof(small));
    timeval tv{10, 0};
    ::setsockopt(fd_, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_port = htons(static_cast<std::uint16_t>(port));
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(fd_, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) == 0) {
      (void)::send(fd_, request.data(), request.size(), MSG_NOSIGNAL);
      char buf[512];
      const ssize_t n = ::recv(fd_, buf, sizeof(buf), 0);
      if (n > 0) first_.assign(buf, static_cast<std::size_t>(n));
    }
  }
  ~SlowReader() { ::close(fd_); }
  SlowReader(const SlowReader&) = delete;
  SlowReader& operator=(const SlowReader&) = delete;
  void Trickle() {
    char buf[256];
    (void)::recv(fd_, buf, sizeof(buf), MSG_DONTWAIT);
  }
  // The status of the answer's first bytes.
  int status() const { return Status(first_); }
  const std::string& first() const { return first_; }

 private:
  int fd_ = -1;
  std::string first_;
};

TEST(FrontDoor, SlowExportReadersAreCappedAndTheServerAnswersMeanwhile) {
  // 4 workers, up to 12; http.max_exports at its default, 8.
  nlohmann::json config = BaseConfig();
  config["http"]["max_threads"] = 12;
  Child child(config);
  REQUIRE_CHILD(child);
  IngestTrack(child, "agv-1", 20000);
  HealthWatch watch(child.http());
  const std::string request = "GET /api/v1/export?format=geojson&from=0&to=" +
                              std::to_string(static_cast<long>(Now()) + 1000) +
                              " HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
  // Fourteen readers (more than the 12 workers): beyond the cap they are answered 503 at once.
  std::vector<std::unique_ptr<SlowReader>> readers;
  for (int i = 0; i < 14; ++i)
    readers.push_back(std::make_unique<SlowReader>(child.http(), request));
  int streaming = 0;
  int busy = 0;
  for (const auto& r : readers) {
    if (r->status() == 200) ++streaming;
    if (r->status() == 503) {
      ++busy;
      EXPECT_NE(r->first().find("Retry-After: "), std::string::npos) << r->first();
    }
  }
  EXPECT_GT(streaming, 0);
  EXPECT_GE(busy, 14 - 8 - 2) << "at most http.max_exports exports (and any that ended) at a time";
  // The streaming ones crawl for 6 s (a read every 500 ms keeps each write within the write
  // timeout) while /healthz and the API are answered.
  for (int step = 0; step < 12; ++step) {
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    for (auto& r : readers) r->Trickle();
  }
  EXPECT_EQ(Status(Get(child.http(), "/api/v1/positions")), 200);
  EXPECT_SERVER_HELD(child, watch);
  std::printf("[ figures  ] %d exports streaming, %d answered 503\n", streaming, busy);
}

}  // namespace
}  // namespace rtls::server
