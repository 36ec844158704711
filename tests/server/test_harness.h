// Shared by the server tests: a small test site, report builders from a true position, a real
// server in-process on free ports with a temporary db, and a blocking Beast WebSocket client with
// timeouts (so a broken server fails a test instead of hanging it).
#pragma once

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <boost/asio/connect.hpp>
#include <boost/asio/ip/tcp.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/ranging.h"
#include "core/site.h"
#include "server/httplib_include.h"
#include "server/server.h"

namespace rtls::server::testing {

// 20 m x 20 m, four anchors at the corners at 3 m, one zone over the left half.
inline constexpr const char* kSiteJson = R"({
  "name": "test-site",
  "bounds": {"min": [0, 0], "max": [20, 20]},
  "tag_height": 1.0,
  "anchors": [{"id": "BS1", "pos": [0, 0, 3.0]}, {"id": "BS2", "pos": [20, 0, 3.0]},
              {"id": "BS3", "pos": [20, 20, 3.0]}, {"id": "BS4", "pos": [0, 20, 3.0]}],
  "zones": [{"id": "Z1", "name": "Left", "polygon": [[0, 0], [10, 0], [10, 20], [0, 20]]},
            {"id": "Z2", "name": "Right", "polygon": [[10, 0], [20, 0], [20, 20], [10, 20]]}],
  "tags": [{"id": "agv-1", "kind": "agv", "height": 1.0},
           {"id": "pallet-1", "kind": "item", "height": 1.0},
           {"id": "ref-1", "kind": "reference", "pos": [5, 5, 1.0]}],
  "radio": {"mode": "twr", "range_sigma": 0.03, "tdoa_sigma": 0.05}
})";

inline core::Site TestSite() {
  core::Site site;
  const core::Status status = core::ParseSite(kSiteJson, &site);
  EXPECT_TRUE(status.ok()) << status.message();
  return site;
}

inline const double kAnchors[4][3] = {{0, 0, 3}, {20, 0, 3}, {20, 20, 3}, {0, 20, 3}};
inline const char* const kAnchorIds[4] = {"BS1", "BS2", "BS3", "BS4"};

inline double Dist(int anchor, double x, double y, double z = 1.0) {
  const double dx = x - kAnchors[anchor][0];
  const double dy = y - kAnchors[anchor][1];
  const double dz = z - kAnchors[anchor][2];
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

// An exact `ranges` report of a tag at (x, y, 1).
inline nlohmann::json RangesReport(const std::string& tag, double t, double x, double y) {
  nlohmann::json ranges = nlohmann::json::array();
  for (int i = 0; i < 4; ++i) ranges.push_back({{"anchor", kAnchorIds[i]}, {"d", Dist(i, x, y)}});
  return {{"type", "ranges"}, {"tag", tag}, {"t", t}, {"ranges", ranges}};
}

// Exact `twr` reports (one per anchor) of one exchange round. With ideal clocks ra = 2 tof + db and
// rb = 2 tof + da, so every formula gives tof back: ads (ra rb - da db) / (ra + rb + da + db) =
// tof.
inline std::vector<nlohmann::json> TwrReports(const std::string& tag, double t, double x, double y,
                                              bool ticks, bool double_sided) {
  std::vector<nlohmann::json> out;
  const double db = 300e-6;
  const double da = 450e-6;
  const double scale = ticks ? 1.0 / core::kDwTickSeconds : 1.0;
  for (int i = 0; i < 4; ++i) {
    const double tof = Dist(i, x, y) / core::kSpeedOfLight;
    nlohmann::json r = {{"type", "twr"},
                        {"tag", tag},
                        {"anchor", kAnchorIds[i]},
                        {"t", t},
                        {"unit", ticks ? "dwt" : "s"}};
    auto value = [&](double seconds) { return ticks ? std::round(seconds * scale) : seconds; };
    r["ra"] = value(2 * tof + db);
    r["db"] = value(db);
    if (double_sided) {
      r["rb"] = value(2 * tof + da);
      r["da"] = value(da);
    }
    out.push_back(r);
  }
  return out;
}

// A TDOA blink: arrivals toa_i = t0 + d_i / c, or pairs dd = |p - b| - |p - a| against BS1.
inline nlohmann::json TdoaReport(const std::string& tag, double t, double x, double y, bool pairs) {
  nlohmann::json r = {{"type", "tdoa"}, {"tag", tag}, {"t", t}};
  if (pairs) {
    r["pairs"] = nlohmann::json::array();
    for (int i = 1; i < 4; ++i) {
      r["pairs"].push_back(
          {{"a", "BS1"}, {"b", kAnchorIds[i]}, {"dd", Dist(i, x, y) - Dist(0, x, y)}});
    }
  } else {
    r["arrivals"] = nlohmann::json::array();
    for (int i = 0; i < 4; ++i) {
      r["arrivals"].push_back(
          {{"anchor", kAnchorIds[i]}, {"toa", 0.001 + Dist(i, x, y) / core::kSpeedOfLight}});
    }
  }
  return r;
}

// A temporary folder, removed with its files at the end.
class TempDir {
 public:
  TempDir() {
    char tmpl[] = "/tmp/rtls_server_test_XXXXXX";
    const char* made = mkdtemp(tmpl);
    path_ = made != nullptr ? made : "/tmp";
  }
  ~TempDir() {
    const std::string command = "rm -rf '" + path_ + "'";
    if (std::system(command.c_str()) != 0)
      std::fprintf(stderr, "could not remove %s\n", path_.c_str());
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// Every answer the tests receive, checked against the OpenAPI documents (docs/api/openapi.json for
// /api/v1 and the rest, docs/api/omlox-hub-2.0.0.json for /v2) by tests/server/openapi_check.py
// when the TestServer that served them goes away. One log per test program.
class AnswerLog {
 public:
  static AnswerLog& Get() {
    static AnswerLog log;
    return log;
  }
  void Answer(const std::string& method, const std::string& path, const httplib::Result& r) {
    if (!r) return;
    Add({{"method", method},
         {"path", path},
         {"status", r->status},
         {"content_type", r->get_header_value("Content-Type")},
         {"body", r->body}});
  }
  // A WebSocket message, checked against components.schemas[schema] of the document at `prefix`.
  void Message(const std::string& schema, const std::string& prefix, const std::string& body) {
    Add({{"schema", schema}, {"spec_prefix", prefix}, {"body", body}});
  }
  // Checks and forgets what was recorded; a failure names the answer and the schema's complaint.
  void Check() {
    std::vector<std::string> lines;
    {
      std::lock_guard<std::mutex> lock(mu_);
      lines.swap(lines_);
    }
    if (lines.empty()) return;
    char tmpl[] = "/tmp/rtls_answers_XXXXXX";
    const int fd = mkstemp(tmpl);
    ASSERT_GE(fd, 0);
    FILE* f = fdopen(fd, "w");
    for (const std::string& line : lines) std::fprintf(f, "%s\n", line.c_str());
    std::fclose(f);
    const std::string src = RTLS_SOURCE_DIR;
    const std::string out = std::string(tmpl) + ".out";
    const std::string command = "python3 '" + src + "/tests/server/openapi_check.py' --spec '" +
                                src + "/docs/api/openapi.json' --spec '" + src +
                                "/docs/api/omlox-hub-2.0.0.json=/v2' '" + tmpl + "' > '" + out +
                                "' 2>&1";
    const int rc = std::system(command.c_str());
    const int code = WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
    std::string text;
    if (FILE* o = std::fopen(out.c_str(), "r")) {
      char buf[4096];
      std::size_t n = 0;
      while ((n = std::fread(buf, 1, sizeof buf, o)) > 0) text.append(buf, n);
      std::fclose(o);
    }
    std::remove(tmpl);
    std::remove(out.c_str());
    if (code == 77 || code == 127) {
      std::fprintf(stderr, "note: answers not checked against the OpenAPI documents: %s\n",
                   code == 77 ? "python3-jsonschema missing" : "python3 missing");
      return;
    }
    EXPECT_EQ(code, 0) << lines.size() << " answers checked against docs/api:\n" << text;
  }

 private:
  void Add(const nlohmann::json& j) {
    std::lock_guard<std::mutex> lock(mu_);
    lines_.push_back(j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace));
  }
  std::mutex mu_;
  std::vector<std::string> lines_;
};

// An httplib::Client whose answers go to the AnswerLog (the ones of the calls below).
class ApiClient : public httplib::Client {
 public:
  using httplib::Client::Client;
  template <typename... A>
  httplib::Result Get(const std::string& path, A&&... a) {
    return Log("GET", path, httplib::Client::Get(path, std::forward<A>(a)...));
  }
  // Braced header lists ({{"Origin", "..."}}) cannot go through the templates.
  httplib::Result Get(const std::string& path, const httplib::Headers& headers) {
    return Log("GET", path, httplib::Client::Get(path, headers));
  }
  httplib::Result Post(const std::string& path, const httplib::Headers& headers,
                       const std::string& body, const std::string& content_type) {
    return Log("POST", path, httplib::Client::Post(path, headers, body, content_type));
  }
  template <typename... A>
  httplib::Result Head(const std::string& path, A&&... a) {
    return Log("HEAD", path, httplib::Client::Head(path, std::forward<A>(a)...));
  }
  template <typename... A>
  httplib::Result Post(const std::string& path, A&&... a) {
    return Log("POST", path, httplib::Client::Post(path, std::forward<A>(a)...));
  }
  template <typename... A>
  httplib::Result Put(const std::string& path, A&&... a) {
    return Log("PUT", path, httplib::Client::Put(path, std::forward<A>(a)...));
  }
  template <typename... A>
  httplib::Result Delete(const std::string& path, A&&... a) {
    return Log("DELETE", path, httplib::Client::Delete(path, std::forward<A>(a)...));
  }

 private:
  static httplib::Result Log(const char* method, const std::string& path, httplib::Result r) {
    AnswerLog::Get().Answer(method, path, r);
    return r;
  }
};

// A real server on free ports with a db in its own temp folder.
class TestServer {
 public:
  // `site`: TestSite() when not given. `site_file`: the site is written to a file in the test's
  // folder (site_path()) and read from it, as --site does, so that PUT /api/v1/site has a file to
  // replace; else it is given in memory.
  explicit TestServer(Settings settings = {}, std::string db_path = "",
                      std::optional<core::Site> site = std::nullopt, bool site_file = false)
      : site_(site ? std::move(*site) : TestSite()) {
    db_path_ = db_path.empty() ? dir_.path() + "/rtls.db" : std::move(db_path);
    if (site_file) {
      site_path_ = dir_.path() + "/site.json";
      FILE* f = std::fopen(site_path_.c_str(), "w");
      EXPECT_NE(f, nullptr);
      if (f != nullptr) {
        std::fputs(kSiteJson, f);
        std::fclose(f);
      }
    }
    settings.http.bind = "127.0.0.1";
    settings.web_root = settings.web_root.empty() ? dir_.path() + "/no-web" : settings.web_root;
    Start(settings);
  }

  void Start(const Settings& settings) {
    server_ = std::make_unique<Server>();
    ServerOptions options;
    if (site_path_.empty()) {
      options.site = site_;
    } else {
      options.site_path = site_path_;
    }
    options.db_path = db_path_;
    options.http_port = 0;
    options.ws_port = 0;
    options.settings = settings;
    options.quiet = true;
    const core::Status status = server_->Start(options);
    ASSERT_TRUE(status.ok()) << status.message();
  }

  Server& server() { return *server_; }
  int http_port() const { return server_->http_port(); }
  int ws_port() const { return server_->ws_port(); }
  const std::string& db_path() const { return db_path_; }
  const std::string& site_path() const { return site_path_; }  // "": the site is in memory
  const std::string& dir() const { return dir_.path(); }

  ~TestServer() {
    server_.reset();
    AnswerLog::Get().Check();
  }

  std::unique_ptr<ApiClient> Client(const std::string& token = "") const {
    auto client = std::make_unique<ApiClient>("127.0.0.1", http_port());
    client->set_connection_timeout(5, 0);
    client->set_read_timeout(10, 0);
    if (!token.empty()) client->set_bearer_token_auth(token.c_str());
    return client;
  }

  // Everything accepted so far processed and committed.
  void Settle() { ASSERT_TRUE(server_->WaitIdle(10000)); }

  void Stop() { server_->Stop(); }

 private:
  TempDir dir_;
  core::Site site_;
  std::string db_path_;
  std::string site_path_;
  std::unique_ptr<Server> server_;
};

// POSTs `body` to /api/v1/reports without a token; the status, 0 when nothing answered.
inline int PostReports(TestServer& server, const nlohmann::json& body) {
  const auto r = server.Client()->Post("/api/v1/reports", body.dump(), "application/json");
  return r ? r->status : 0;
}

// Polls `condition` until it holds or `timeout` passes (for results that arrive on their own
// schedule, such as a TWR epoch closed by the engine's tick). True when it held.
inline bool Eventually(const std::function<bool()>& condition,
                       std::chrono::milliseconds timeout = std::chrono::milliseconds(10000)) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (condition()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return condition();
}

// A WebSocket client whose every operation has a timeout (async ops on a tcp_stream with expiry,
// run on a private io_context).
class WsClient {
 public:
  // Connects and handshakes; `status` gets the HTTP status of a refused handshake (0 when it
  // succeeded or failed otherwise).
  // `receive_buffer` > 0 shrinks the socket's receive buffer first (a client that stalls sooner).
  bool Connect(int port, const std::string& target, const std::string& bearer = "",
               int* status = nullptr, int receive_buffer = 0) {
    namespace beast = boost::beast;
    namespace websocket = beast::websocket;
    boost::asio::ip::tcp::endpoint endpoint(boost::asio::ip::make_address("127.0.0.1"),
                                            static_cast<unsigned short>(port));
    beast::error_code ec;
    if (receive_buffer > 0) {
      Lowest().socket().open(boost::asio::ip::tcp::v4(), ec);
      Lowest().socket().set_option(boost::asio::socket_base::receive_buffer_size(receive_buffer),
                                   ec);
    }
    Lowest().expires_after(std::chrono::seconds(5));
    Lowest().connect(endpoint, ec);
    if (ec) return false;
    if (!bearer.empty()) {
      ws_.set_option(websocket::stream_base::decorator([bearer](websocket::request_type& req) {
        req.set(beast::http::field::authorization, "Bearer " + bearer);
      }));
    }
    websocket::response_type response;
    bool done = false;
    Lowest().expires_after(std::chrono::seconds(5));
    ws_.async_handshake(response, "127.0.0.1:" + std::to_string(port), target,
                        [&](beast::error_code e) {
                          ec = e;
                          done = true;
                        });
    Run();
    if (status != nullptr) *status = ec ? static_cast<int>(response.result_int()) : 0;
    // Messages of the feeds with a documented shape go to the AnswerLog.
    if (target.rfind("/ws/live", 0) == 0) {
      schema_ = "LiveMessage";
      prefix_.clear();
    } else if (target.rfind("/v2/ws/socket", 0) == 0) {
      omlox_ = true;
      prefix_ = "/v2";
    }
    return done && !ec;
  }

  // The next text message, or nullopt after `timeout` or an error.
  std::optional<std::string> Read(
      std::chrono::milliseconds timeout = std::chrono::milliseconds(5000)) {
    namespace beast = boost::beast;
    beast::error_code ec;
    bool done = false;
    Lowest().expires_after(timeout);
    ws_.async_read(buffer_, [&](beast::error_code e, std::size_t) {
      ec = e;
      done = true;
    });
    Run();
    if (!done || ec) return std::nullopt;
    std::string text = beast::buffers_to_string(buffer_.data());
    buffer_.consume(buffer_.size());
    if (omlox_) {
      LogOmlox(text);
    } else if (!schema_.empty()) {
      AnswerLog::Get().Message(schema_, prefix_, text);
    }
    return text;
  }

  // The next message of `type` (skipping others such as pings), parsed.
  std::optional<nlohmann::json> ReadType(
      const std::string& type,
      std::chrono::milliseconds timeout = std::chrono::milliseconds(5000)) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          deadline - std::chrono::steady_clock::now());
      std::optional<std::string> text = Read(left);
      if (!text) return std::nullopt;
      nlohmann::json j = nlohmann::json::parse(*text, nullptr, false);
      if (j.is_object() && j.value("type", "") == type) return j;
      if (type.empty() && !j.is_discarded()) return j;
    }
    return std::nullopt;
  }

  bool Write(const std::string& text) {
    namespace beast = boost::beast;
    beast::error_code ec;
    bool done = false;
    Lowest().expires_after(std::chrono::seconds(5));
    ws_.text(true);
    ws_.async_write(boost::asio::buffer(text), [&](beast::error_code e, std::size_t) {
      ec = e;
      done = true;
    });
    Run();
    return done && !ec;
  }

 private:
  boost::beast::tcp_stream& Lowest() { return boost::beast::get_lowest_layer(ws_); }
  void Run() {
    ioc_.restart();
    ioc_.run();
  }

  // An omlox socket message, checked against the omlox file's schema of its event, and each
  // payload item against its topic's object (the file types the items as strings: a defect).
  void LogOmlox(const std::string& text) {
    const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
    const std::string event = j.is_object() ? j.value("event", "") : "";
    if (event == "message") {
      AnswerLog::Get().Message("WebsocketMessage", prefix_, text);
      static const std::map<std::string, std::string> kItem = {
          {"location_updates", "Location"},
          {"fence_events", "FenceEvent"},
          {"trackable_motions", "TrackableMotion"},
          {"collision_events", "CollisionEvent"}};
      auto item = kItem.find(j.value("topic", ""));
      if (item == kItem.end() || !j.contains("payload") || !j["payload"].is_array()) return;
      for (const auto& p : j["payload"]) AnswerLog::Get().Message(item->second, prefix_, p.dump());
    } else if (event == "subscribed") {
      AnswerLog::Get().Message("WebsocketSubscriptionResponse", prefix_, text);
    } else if (event == "error") {
      AnswerLog::Get().Message("WebsocketError", prefix_, text);
    }
    // "unsubscribed" has no schema in the file.
  }

  bool omlox_ = false;
  boost::asio::io_context ioc_;
  boost::beast::websocket::stream<boost::beast::tcp_stream> ws_{ioc_};
  boost::beast::flat_buffer buffer_;
  std::string schema_;  // components.schemas name the messages are checked against; "": none
  std::string prefix_;
};

}  // namespace rtls::server::testing
