#include "server/ws_server.h"

#include <malloc.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <deque>
#include <future>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <thread>
#include <utility>
#include <vector>

#include "db/wall_clock.h"
#include "server/codec.h"
#include "server/front_door.h"
#include "server/omlox_hub.h"
#include "server/omlox_socket.h"
#include "server/omlox_wire.h"
#include "server/wire.h"

namespace rtls::server {
namespace {

namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
namespace net = boost::asio;
using tcp = net::ip::tcp;
using Message = std::shared_ptr<const std::string>;

// Cap of fixes waiting for the next live batch: a burst beyond it (no client could take it in
// 100 ms anyway) keeps the newest and counts the rest as dropped from the live feed only (the db
// still gets every fix).
constexpr std::size_t kMaxPendingFixes = 200000;

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::string PercentDecode(std::string_view s) {
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size() && HexValue(s[i + 1]) >= 0 && HexValue(s[i + 2]) >= 0) {
      out.push_back(static_cast<char>(HexValue(s[i + 1]) * 16 + HexValue(s[i + 2])));
      i += 2;
    } else if (s[i] == '+') {
      out.push_back(' ');
    } else {
      out.push_back(s[i]);
    }
  }
  return out;
}

// The value of `key` in a query string "a=1&token=x", percent-decoded; "" when absent.
std::string QueryValue(std::string_view query, std::string_view key) {
  while (!query.empty()) {
    const std::size_t amp = query.find('&');
    const std::string_view part = query.substr(0, amp);
    const std::size_t eq = part.find('=');
    if (part.substr(0, eq) == key && eq != std::string_view::npos) {
      return PercentDecode(part.substr(eq + 1));
    }
    if (amp == std::string_view::npos) break;
    query.remove_prefix(amp + 1);
  }
  return {};
}

// One live batch, shared by every session's strand.
struct LiveBatch {
  std::vector<core::Fix> fixes;
  std::vector<core::ZoneEvent> events;
  std::vector<core::ProximityEvent> proximity;
  Message all_fixes;                   // the batch for unsubscribed clients; null when no fixes
  std::vector<Message> all_events;     // one message per event
  std::vector<Message> all_proximity;  // one message per proximity event
  std::vector<Message> notices;        // for every client (PublishMessage)
};

}  // namespace

namespace {

// Every Session counts in `open` from its construction to its destruction, and in
// `handshaking[address]` until its handshake ends. Thread safe.
struct ConnectionCaps {
  std::mutex mu;
  int open = 0;
  std::map<std::string, int> handshaking;

  // Takes a place for a new connection from `address`; false when a cap is reached.
  bool Admit(const std::string& address, int max_open, int max_handshaking) {
    std::lock_guard<std::mutex> lock(mu);
    if (open >= max_open) return false;
    auto it = handshaking.find(address);
    if (it != handshaking.end() && it->second >= max_handshaking) return false;
    ++handshaking[address];
    ++open;
    return true;
  }
  void HandshakeEnded(const std::string& address) {
    std::lock_guard<std::mutex> lock(mu);
    auto it = handshaking.find(address);
    if (it != handshaking.end() && --it->second <= 0) handshaking.erase(it);
  }
  void Left() {
    std::lock_guard<std::mutex> lock(mu);
    --open;
  }
};

class Session : public std::enable_shared_from_this<Session> {
 public:
  enum class Kind { kUnknown, kLive, kIngest, kOmlox };

  // `buffered`: bytes read from the socket already (an adopted connection's request head).
  Session(tcp::socket socket, WsServer::Impl* server, std::string address,
          std::string_view buffered = {});
  ~Session();

  void Run();
  // Thread safe: hop onto the session's strand.
  void DeliverBatch(std::shared_ptr<const LiveBatch> batch);
  void DeliverMessage(Message message);
  void DeliverOmlox(std::shared_ptr<const omlox::Outbound> batch);
  // The answer of the ingest frame handed to the ingest workers; reads the next frame after it.
  void IngestReplied(std::string reply);
  void Close();
  Kind kind() const { return kind_.load(); }

 private:
  void OnRequest(beast::error_code ec);
  void Reject(http::status status, std::string body);
  void OnAccept(beast::error_code ec);
  void DoRead();
  void OnRead(beast::error_code ec);
  void HandleLiveText(const std::string& text);
  void Enqueue(Message message);
  void DoWrite();
  void OnWrite(beast::error_code ec);
  bool Wants(const std::string& tag) const { return !filter_ || filter_->count(tag) > 0; }
  void SendSnapshot();
  void HandshakeDone();  // leaves the per-address handshake count
  bool OriginAllowed(std::string* why) const;

  websocket::stream<beast::tcp_stream> ws_;
  WsServer::Impl* server_;  // outlives every session's handlers (see Impl::Stop)
  beast::flat_buffer buffer_;
  http::request<http::string_body> req_;
  std::optional<http::response<http::string_body>> res_;
  std::atomic<Kind> kind_{Kind::kUnknown};
  std::deque<Message> queue_;
  std::size_t queued_bytes_ = 0;
  bool writing_ = false;
  bool closed_ = false;
  bool counted_ = false;
  std::shared_ptr<ConnectionCaps> caps_;
  std::string address_;  // the peer's address, for the handshake count
  bool handshaking_ = true;
  Message snapshot_;             // the snapshot queued and not yet sent (one at a time)
  bool snapshot_again_ = false;  // a subscribe came meanwhile: one more snapshot after it
  std::optional<std::set<std::string>> filter_;  // subscribe: only these tags
  std::unique_ptr<omlox::Socket> omlox_;         // kOmlox: the subscriptions
};

}  // namespace

struct WsServer::Impl {
  Impl(WsServerOptions o, const Authorizer* a, const Ingestor* i, const Pipeline* p, Metrics* m)
      : options(std::move(o)),
        auth(a),
        ingestor(i),
        pipeline(p),
        metrics(m),
        acceptor(net::make_strand(ioc)),
        batch_timer(ioc),
        ping_timer(ioc),
        accept_timer(acceptor.get_executor()) {}

  // Declared first: destroyed last, after the acceptor and timers that use it; the sessions'
  // pending handlers die with it (they only touch `metrics`, which outlives the server).
  net::io_context ioc;
  const WsServerOptions options;
  const Authorizer* auth;
  const Ingestor* ingestor;
  const Pipeline* pipeline;
  Metrics* metrics;
  tcp::acceptor acceptor;
  net::steady_timer batch_timer;
  net::steady_timer ping_timer;
  net::steady_timer accept_timer;  // backs off after an accept error (EMFILE)
  std::vector<std::thread> threads;
  int port = 0;
  bool started = false;
  std::atomic<bool> stopping{false};

  std::mutex sessions_mu;
  std::vector<std::weak_ptr<Session>> sessions;

  // The connection caps (shared with the sessions, which may outlive the rest of Impl while the
  // io_context is destroyed).
  std::shared_ptr<ConnectionCaps> caps = std::make_shared<ConnectionCaps>();

  omlox::Hub* hub = nullptr;  // /v2/ws/socket served when set
  bool omit_subscription_id = false;

  // /ws/ingest frames are decoded on these threads, not on the io threads (issue #19: an ingest
  // flood got live clients dropped as slow, their writes waiting behind the decoding). A
  // connection has one frame here at a time (it reads the next after the answer, so a flooding
  // client is held back by TCP), and the frames waiting hold at most ws.ingest_queue_bytes: a
  // frame beyond is answered 503 overloaded at once.
  struct IngestJob {
    std::shared_ptr<Session> session;
    std::string body;
  };
  std::mutex ingest_mu;
  std::condition_variable ingest_cv;
  std::deque<IngestJob> ingest_jobs;
  std::size_t ingest_bytes = 0;
  bool ingest_stop = false;
  std::vector<std::thread> ingest_threads;

  // False when the queue is full (the caller answers 503).
  bool SubmitIngest(std::shared_ptr<Session> session, std::string body) {
    {
      std::lock_guard<std::mutex> lock(ingest_mu);
      if (ingest_stop) return false;
      if (!ingest_jobs.empty() && ingest_bytes + body.size() > options.ws.ingest_queue_bytes)
        return false;
      ingest_bytes += body.size();
      ingest_jobs.push_back({std::move(session), std::move(body)});
    }
    ingest_cv.notify_one();
    return true;
  }

  void IngestWork() {
    for (;;) {
      IngestJob job;
      {
        std::unique_lock<std::mutex> lock(ingest_mu);
        ingest_cv.wait(lock, [this] { return ingest_stop || !ingest_jobs.empty(); });
        if (ingest_stop) return;  // what still waits is dropped with its connection
        job = std::move(ingest_jobs.front());
        ingest_jobs.pop_front();
        ingest_bytes -= job.body.size();
      }
      IngestReply reply = ingestor->Handle(job.body, false);
      const bool large = job.body.size() > (std::size_t{1} << 20);
      std::string().swap(job.body);
      if (large) malloc_trim(0);  // the decoder's memory back to the system, not kept by glibc
      job.session->IngestReplied(std::move(reply.body));
    }
  }

  void StopIngest() {
    {
      std::lock_guard<std::mutex> lock(ingest_mu);
      ingest_stop = true;
      ingest_jobs.clear();
      ingest_bytes = 0;
    }
    ingest_cv.notify_all();
    for (auto& t : ingest_threads) t.join();
    ingest_threads.clear();
  }

  std::mutex pending_mu;
  std::vector<core::Fix> pending_fixes;
  std::vector<core::ZoneEvent> pending_events;
  std::vector<core::ProximityEvent> pending_proximity;
  std::vector<std::string> pending_notices;

  void Register(const std::shared_ptr<Session>& s) {
    std::lock_guard<std::mutex> lock(sessions_mu);
    sessions.push_back(s);
  }

  std::vector<std::shared_ptr<Session>> Live() {
    std::vector<std::shared_ptr<Session>> out;
    std::lock_guard<std::mutex> lock(sessions_mu);
    std::vector<std::weak_ptr<Session>> kept;
    for (auto& w : sessions) {
      if (auto s = w.lock()) {
        out.push_back(s);
        kept.push_back(w);
      }
    }
    sessions.swap(kept);
    return out;
  }

  void DoAccept() {
    acceptor.async_accept(net::make_strand(ioc), [this](beast::error_code ec, tcp::socket socket) {
      if (ec) {
        if (ec == net::error::operation_aborted || stopping) return;
        // Out of descriptors (EMFILE, ENFILE) or another error: accepting again at once would
        // spin on the same error; wait a little for connections to close.
        accept_timer.expires_after(std::chrono::milliseconds(100));
        accept_timer.async_wait([this](beast::error_code e) {
          if (!e && !stopping) DoAccept();
        });
        return;
      }
      beast::error_code ignored;
      const std::string address = socket.remote_endpoint(ignored).address().to_string();
      if (!caps->Admit(address, options.ws.max_connections,
                       options.ws.max_handshakes_per_address)) {
        socket.close(ignored);  // beyond a cap: closed before anything is read
      } else {
        socket.set_option(tcp::no_delay(true), ignored);
        std::make_shared<Session>(std::move(socket), this, address)->Run();
      }
      if (!stopping) DoAccept();
    });
  }

  void ArmBatch() {
    batch_timer.expires_after(std::chrono::milliseconds(options.ws.batch_ms));
    batch_timer.async_wait([this](beast::error_code ec) {
      if (ec || stopping) return;
      FlushBatch();
      ArmBatch();
    });
  }

  void ArmPing() {
    ping_timer.expires_after(std::chrono::seconds(options.ws.ping_interval_s));
    ping_timer.async_wait([this](beast::error_code ec) {
      if (ec || stopping) return;
      auto ping = std::make_shared<const std::string>(LivePingMessage());
      for (auto& s : Live()) {
        if (s->kind() == Session::Kind::kLive) s->DeliverMessage(ping);
      }
      ArmPing();
    });
  }

  void FlushBatch() {
    auto batch = std::make_shared<LiveBatch>();
    {
      std::lock_guard<std::mutex> lock(pending_mu);
      batch->fixes.swap(pending_fixes);
      batch->events.swap(pending_events);
      batch->proximity.swap(pending_proximity);
      for (std::string& n : pending_notices)
        batch->notices.push_back(std::make_shared<const std::string>(std::move(n)));
      pending_notices.clear();
    }
    // The created fences' entries and exits (their deadlines pass without fixes too).
    const std::vector<omlox::FenceEvent> fence_events =
        hub != nullptr ? hub->TrackFences(batch->fixes, db::WallClockNow())
                       : std::vector<omlox::FenceEvent>{};
    if (batch->fixes.empty() && batch->events.empty() && batch->proximity.empty() &&
        batch->notices.empty() && fence_events.empty()) {
      return;
    }
    const std::vector<std::shared_ptr<Session>> clients = Live();
    bool live = false, omlox_clients = false;
    for (const auto& s : clients) {
      live = live || s->kind() == Session::Kind::kLive;
      omlox_clients = omlox_clients || s->kind() == Session::Kind::kOmlox;
    }
    if (omlox_clients && hub != nullptr) {
      // Encoded once for every omlox connection.
      std::shared_ptr<const omlox::Outbound> out =
          omlox::BuildOutbound(*hub, batch->fixes, batch->events, fence_events, batch->proximity);
      if (!out->empty()) {
        for (const auto& s : clients) {
          if (s->kind() == Session::Kind::kOmlox) s->DeliverOmlox(out);
        }
      }
    }
    if (!live) return;
    if (!batch->fixes.empty()) {
      std::vector<const core::Fix*> all;
      all.reserve(batch->fixes.size());
      for (const core::Fix& f : batch->fixes) all.push_back(&f);
      batch->all_fixes = std::make_shared<const std::string>(LiveFixesMessage("fixes", all));
    }
    for (const core::ZoneEvent& e : batch->events) {
      batch->all_events.push_back(std::make_shared<const std::string>(LiveZoneMessage(e)));
    }
    for (const core::ProximityEvent& e : batch->proximity) {
      batch->all_proximity.push_back(std::make_shared<const std::string>(LiveProximityMessage(e)));
    }
    std::shared_ptr<const LiveBatch> shared = batch;
    for (auto& s : clients) {
      if (s->kind() == Session::Kind::kLive) s->DeliverBatch(shared);
    }
  }
};

namespace {

Session::Session(tcp::socket socket, WsServer::Impl* server, std::string address,
                 std::string_view buffered)
    : ws_(std::move(socket)), server_(server), caps_(server->caps), address_(std::move(address)) {
  if (!buffered.empty()) {
    const auto space = buffer_.prepare(buffered.size());
    std::memcpy(space.data(), buffered.data(), buffered.size());
    buffer_.commit(buffered.size());
  }
}

Session::~Session() {
  if (counted_) server_->metrics->ws_clients.fetch_sub(1, std::memory_order_relaxed);
  HandshakeDone();
  caps_->Left();
}

void Session::HandshakeDone() {
  if (!handshaking_) return;
  handshaking_ = false;
  caps_->HandshakeEnded(address_);
}

bool Session::OriginAllowed(std::string* why) const {
  const std::string host = HostOf(std::string(req_[http::field::host]));
  const std::vector<std::string>& hosts = server_->options.allowed_hosts;
  if (!hosts.empty() && std::find(hosts.begin(), hosts.end(), host) == hosts.end()) {
    *why = "Host: \"" + host + "\" is not one of http.allowed_hosts";
    return false;
  }
  // No Origin: not a browser (a gateway, a script); browsers always send one on a WebSocket.
  const std::string origin(req_[http::field::origin]);
  if (req_.find(http::field::origin) == req_.end()) return true;
  for (const std::string& allowed : server_->options.cors_origins) {
    if (allowed == "*" || allowed == origin) return true;
  }
  // The page's own server: the Origin's host is the one this request was sent to (the ports
  // differ, HTTP's and WebSocket's).
  const std::size_t scheme = origin.find("://");
  if (scheme != std::string::npos && !host.empty() && HostOf(origin.substr(scheme + 3)) == host) {
    return true;
  }
  *why = "Origin: \"" + origin.substr(0, 200) + "\" is neither this server nor one of cors_origins";
  return false;
}

void Session::Run() {
  beast::get_lowest_layer(ws_).expires_after(
      std::chrono::seconds(server_->options.ws.handshake_timeout_s));
  http::async_read(
      ws_.next_layer(), buffer_, req_,
      [self = shared_from_this()](beast::error_code ec, std::size_t) { self->OnRequest(ec); });
}

void Session::Reject(http::status status, std::string body) {
  res_.emplace(status, req_.version());
  res_->set(http::field::content_type, "application/json");
  res_->keep_alive(false);
  res_->body() = std::move(body);
  res_->prepare_payload();
  http::async_write(
      ws_.next_layer(), *res_, [self = shared_from_this()](beast::error_code, std::size_t) {
        beast::error_code ignored;
        beast::get_lowest_layer(self->ws_).socket().shutdown(tcp::socket::shutdown_send, ignored);
      });
}

void Session::OnRequest(beast::error_code ec) {
  if (ec) return;
  std::string why;
  if (!OriginAllowed(&why))
    return Reject(http::status::forbidden, ErrorJson(why, "forbidden_origin"));
  const std::string target(req_.target());
  const std::size_t q = target.find('?');
  const std::string path = target.substr(0, q);
  const std::string query = q == std::string::npos ? std::string() : target.substr(q + 1);
  Access access = Access::kRead;
  if (path == "/ws/live") {
    kind_ = Kind::kLive;
  } else if (path == "/ws/ingest") {
    kind_ = Kind::kIngest;
    access = Access::kIngest;
  } else if (path == "/v2/ws/socket" && server_->hub != nullptr) {
    // Reads and publishing (a client's location_updates are pushes, as PUT .../location with
    // the ingest token would be) under the read token: omlox clients open one socket for both.
    kind_ = Kind::kOmlox;
  } else {
    return Reject(http::status::not_found,
                  ErrorJson("path: " + path + " is not served here (/ws/live, /ws/ingest" +
                                (server_->hub != nullptr ? ", /v2/ws/socket)" : ")"),
                            "not_found"));
  }
  if (!websocket::is_upgrade(req_)) {
    return Reject(http::status::upgrade_required,
                  ErrorJson("Upgrade: " + path + " is a WebSocket endpoint", "upgrade_required"));
  }
  std::string token(BearerToken(std::string(req_[http::field::authorization])));
  if (token.empty()) token = QueryValue(query, "token");
  // The page's login cookie (auth.h) stands in for the read token on /ws/live only.
  if (token.empty() && kind_ == Kind::kLive)
    token = CookieToken(std::string(req_[http::field::cookie]));
  const AuthResult auth = server_->auth->Check(access, token);
  if (auth != AuthResult::kOk) {
    server_->metrics->auth_failures.fetch_add(1, std::memory_order_relaxed);
    return Reject(AuthStatus(auth) == 403 ? http::status::forbidden : http::status::unauthorized,
                  AuthErrorJson(auth));
  }
  beast::get_lowest_layer(ws_).expires_never();
  ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
  ws_.read_message_max(kind_ == Kind::kLive ? server_->options.ws.max_live_message_bytes
                                            : server_->options.max_frame_bytes);
  // omlox clients must get each message in one frame (OMLOX.md section 8 rule 3).
  if (kind_ == Kind::kOmlox) ws_.auto_fragment(false);
  ws_.set_option(websocket::stream_base::decorator([](websocket::response_type& res) {
    res.set(http::field::server, "rtls-server");  // not Beast's name and version
  }));
  ws_.async_accept(req_, [self = shared_from_this()](beast::error_code e) { self->OnAccept(e); });
}

void Session::OnAccept(beast::error_code ec) {
  HandshakeDone();
  if (ec) return;
  counted_ = true;
  server_->metrics->ws_clients.fetch_add(1, std::memory_order_relaxed);
  server_->metrics->ws_connections.fetch_add(1, std::memory_order_relaxed);
  server_->Register(shared_from_this());
  if (kind_ == Kind::kLive) SendSnapshot();
  if (kind_ == Kind::kOmlox) {
    omlox::SocketOptions o;
    o.omit_subscription_id = server_->omit_subscription_id;
    o.zone_id = server_->hub->zone().id;
    WsServer::Impl* server = server_;
    omlox_ = std::make_unique<omlox::Socket>(
        o, [server](std::vector<omlox::Location> locations) -> std::string {
          std::string error;
          const auto n = static_cast<std::int64_t>(locations.size());
          if (server->hub->Push(locations, db::WallClockNow(), &error) !=
              omlox::Hub::PushResult::kOk) {
            return "payload" + error;
          }
          server->metrics->omlox_published.fetch_add(n, std::memory_order_relaxed);
          return {};
        });
  }
  DoRead();
}

void Session::SendSnapshot() {
  if (snapshot_) {
    snapshot_again_ = true;  // one waits to be sent already: a fresh one after it
    return;
  }
  const std::vector<core::Fix> latest = server_->pipeline->LatestFixes();
  std::vector<const core::Fix*> chosen;
  for (const core::Fix& f : latest) {
    if (Wants(f.tag)) chosen.push_back(&f);
  }
  snapshot_ = std::make_shared<const std::string>(LiveFixesMessage("snapshot", chosen));
  Enqueue(snapshot_);
}

void Session::DoRead() {
  ws_.async_read(buffer_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
    self->OnRead(ec);
  });
}

void Session::OnRead(beast::error_code ec) {
  if (ec) {
    closed_ = true;
    return;
  }
  const bool text = ws_.got_text();
  std::string message = beast::buffers_to_string(buffer_.data());
  buffer_.consume(buffer_.size());
  if (kind_ == Kind::kIngest) {
    if (!text) {
      Enqueue(std::make_shared<const std::string>(
          ErrorJson("frame: expected a text frame with an ingest body", "invalid_body")));
    } else if (server_->SubmitIngest(shared_from_this(), std::move(message))) {
      return;  // IngestReplied reads the next frame
    } else {
      server_->metrics->ingest_overloaded.fetch_add(1, std::memory_order_relaxed);
      Enqueue(std::make_shared<const std::string>(OverloadedJson(
          "overloaded: the WebSocket ingest queue is full (ws.ingest_queue_bytes); nothing of "
          "this frame was accepted, retry it",
          1)));
    }
  } else if (kind_ == Kind::kOmlox) {
    std::int64_t refused = 0;
    const std::vector<std::string> replies =
        text ? omlox_->Handle(message, &refused)
             : std::vector<std::string>{
                   omlox::WsErrorJson(omlox::kInvalidPayload, "frame: expected a text frame")};
    if (refused > 0)
      server_->metrics->omlox_publish_refused.fetch_add(refused, std::memory_order_relaxed);
    for (const std::string& r : replies) Enqueue(std::make_shared<const std::string>(r));
  } else if (text) {
    HandleLiveText(message);
  }
  if (!closed_) DoRead();
}

void Session::HandleLiveText(const std::string& text) {
  const nlohmann::json msg = nlohmann::json::parse(text, nullptr, false);
  if (msg.is_discarded() || !msg.is_object()) {
    return Enqueue(
        std::make_shared<const std::string>(ErrorJson("message: not JSON", "invalid_json")));
  }
  const auto type = msg.find("type");
  if (type == msg.end() || !type->is_string() || type->get<std::string>() != "subscribe") {
    return Enqueue(std::make_shared<const std::string>(
        ErrorJson("type: expected \"subscribe\"", "invalid_message")));
  }
  const auto tags = msg.find("tags");
  if (tags == msg.end() || tags->is_null()) {
    filter_.reset();  // no list: everything again
  } else if (!tags->is_array()) {
    return Enqueue(std::make_shared<const std::string>(
        ErrorJson("tags: expected an array of tag ids", "invalid_message")));
  } else if (tags->size() > server_->options.ws.max_subscribe_tags) {
    return Enqueue(std::make_shared<const std::string>(
        ErrorJson("tags: more than " + std::to_string(server_->options.ws.max_subscribe_tags) +
                      " ids (ws.max_subscribe_tags)",
                  "invalid_message")));
  } else {
    std::set<std::string> wanted;
    for (std::size_t i = 0; i < tags->size(); ++i) {
      const auto& t = (*tags)[i];
      if (!t.is_string() || !core::IsValidId(t.get<std::string>())) {
        return Enqueue(std::make_shared<const std::string>(
            ErrorJson("tags[" + std::to_string(i) + "]: expected a tag id", "invalid_message")));
      }
      wanted.insert(t.get<std::string>());
    }
    filter_ = std::move(wanted);
  }
  // A fresh snapshot of what the client now watches, so it starts from a complete picture.
  SendSnapshot();
}

void Session::DeliverBatch(std::shared_ptr<const LiveBatch> batch) {
  net::post(ws_.get_executor(), [self = shared_from_this(), batch = std::move(batch)] {
    if (self->closed_) return;
    if (batch->all_fixes) {
      if (!self->filter_) {
        self->Enqueue(batch->all_fixes);
      } else {
        std::vector<const core::Fix*> chosen;
        for (const core::Fix& f : batch->fixes) {
          if (self->Wants(f.tag)) chosen.push_back(&f);
        }
        if (!chosen.empty()) {
          self->Enqueue(std::make_shared<const std::string>(LiveFixesMessage("fixes", chosen)));
        }
      }
    }
    for (std::size_t i = 0; i < batch->events.size(); ++i) {
      if (self->Wants(batch->events[i].tag)) self->Enqueue(batch->all_events[i]);
    }
    for (std::size_t i = 0; i < batch->proximity.size(); ++i) {
      const core::ProximityEvent& e = batch->proximity[i];
      if (self->Wants(e.agv) || self->Wants(e.person)) self->Enqueue(batch->all_proximity[i]);
    }
    for (const auto& n : batch->notices) self->Enqueue(n);
  });
}

void Session::DeliverOmlox(std::shared_ptr<const omlox::Outbound> batch) {
  net::post(ws_.get_executor(), [self = shared_from_this(), batch = std::move(batch)] {
    if (self->closed_ || !self->omlox_) return;
    for (std::string& m : self->omlox_->Deliver(*batch)) {
      self->Enqueue(std::make_shared<const std::string>(std::move(m)));
    }
  });
}

void Session::IngestReplied(std::string reply) {
  net::post(ws_.get_executor(), [self = shared_from_this(), reply = std::move(reply)]() mutable {
    self->Enqueue(std::make_shared<const std::string>(std::move(reply)));
    if (!self->closed_) self->DoRead();
  });
}

void Session::DeliverMessage(Message message) {
  net::post(ws_.get_executor(),
            [self = shared_from_this(), message = std::move(message)] { self->Enqueue(message); });
}

void Session::Close() {
  net::post(ws_.get_executor(), [self = shared_from_this()] {
    self->closed_ = true;
    beast::error_code ignored;
    beast::get_lowest_layer(self->ws_).socket().close(ignored);
  });
}

void Session::Enqueue(Message message) {
  if (closed_) return;
  if (queue_.size() >= server_->options.ws.send_queue_messages ||
      queued_bytes_ + message->size() > server_->options.ws.send_queue_bytes) {
    // A client that does not read: drop it rather than buffer without bound.
    server_->metrics->ws_dropped_slow.fetch_add(1, std::memory_order_relaxed);
    closed_ = true;
    queue_.clear();
    queued_bytes_ = 0;
    beast::error_code ignored;
    beast::get_lowest_layer(ws_).socket().close(ignored);
    return;
  }
  queued_bytes_ += message->size();
  queue_.push_back(std::move(message));
  if (!writing_) DoWrite();
}

void Session::DoWrite() {
  writing_ = true;
  ws_.text(true);
  ws_.async_write(
      net::buffer(*queue_.front()),
      [self = shared_from_this()](beast::error_code ec, std::size_t) { self->OnWrite(ec); });
}

void Session::OnWrite(beast::error_code ec) {
  writing_ = false;
  if (ec) {
    closed_ = true;
    queue_.clear();
    queued_bytes_ = 0;
    return;
  }
  server_->metrics->ws_messages_sent.fetch_add(1, std::memory_order_relaxed);
  if (!queue_.empty()) {
    queued_bytes_ -= queue_.front()->size();
    const bool was_snapshot = queue_.front() == snapshot_;
    queue_.pop_front();
    if (was_snapshot) {
      snapshot_.reset();
      if (snapshot_again_) {
        snapshot_again_ = false;
        SendSnapshot();
      }
    }
  }
  if (!queue_.empty() && !closed_) DoWrite();
}

}  // namespace

WsServer::WsServer(WsServerOptions options, const Authorizer* auth, const Ingestor* ingestor,
                   const Pipeline* pipeline, Metrics* metrics)
    : impl_(std::make_unique<Impl>(std::move(options), auth, ingestor, pipeline, metrics)) {}

WsServer::~WsServer() { Stop(); }

core::Status WsServer::Start() {
  Impl& s = *impl_;
  beast::error_code ec;
  const net::ip::address address = net::ip::make_address(s.options.bind, ec);
  if (ec) return core::Status::Error("ws: bind address " + s.options.bind + ": " + ec.message());
  const tcp::endpoint endpoint(address, static_cast<unsigned short>(s.options.port));
  s.acceptor.open(endpoint.protocol(), ec);
  if (!ec) s.acceptor.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) s.acceptor.bind(endpoint, ec);
  if (!ec) s.acceptor.listen(net::socket_base::max_listen_connections, ec);
  if (ec) {
    return core::Status::Error("ws: cannot listen on " + s.options.bind + ":" +
                               std::to_string(s.options.port) + ": " + ec.message());
  }
  s.port = s.acceptor.local_endpoint().port();
  s.DoAccept();
  s.ArmBatch();
  s.ArmPing();
  s.started = true;
  for (int i = 0; i < s.options.ws.ingest_threads; ++i)
    s.ingest_threads.emplace_back([&s] { s.IngestWork(); });
  for (int i = 0; i < s.options.ws.threads; ++i) s.threads.emplace_back([&s] { s.ioc.run(); });
  return core::Status::Ok();
}

void WsServer::Stop() {
  Impl& s = *impl_;
  if (!s.started || s.stopping.exchange(true)) return;
  // Close everything on the io threads, wait (bounded) for that, then stop the loop.
  auto done = std::make_shared<std::promise<void>>();
  std::future<void> closed = done->get_future();
  net::post(s.acceptor.get_executor(), [&s, done] {
    beast::error_code ignored;
    s.acceptor.close(ignored);
    s.accept_timer.cancel();
    s.batch_timer.cancel();
    s.ping_timer.cancel();
    for (auto& session : s.Live()) session->Close();
    done->set_value();
  });
  closed.wait_for(std::chrono::seconds(2));
  s.StopIngest();
  s.ioc.stop();
  for (auto& t : s.threads) t.join();
  s.threads.clear();
}

int WsServer::port() const { return impl_->port; }

void WsServer::SetOmlox(omlox::Hub* hub, bool omit_subscription_id) {
  impl_->hub = hub;
  impl_->omit_subscription_id = omit_subscription_id;
}

void WsServer::Adopt(int fd, std::string buffered) {
  Impl& s = *impl_;
  if (!s.started || s.stopping) {
    ::close(fd);
    return;
  }
  sockaddr_storage addr{};
  socklen_t len = sizeof(addr);
  const bool v6 = ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0 &&
                  addr.ss_family == AF_INET6;
  tcp::socket socket(net::make_strand(s.ioc));
  beast::error_code ec;
  socket.assign(v6 ? tcp::v6() : tcp::v4(), fd, ec);
  if (ec) {
    ::close(fd);
    return;
  }
  const std::string address = socket.remote_endpoint(ec).address().to_string();
  if (!s.caps->Admit(address, s.options.ws.max_connections,
                     s.options.ws.max_handshakes_per_address)) {
    socket.close(ec);  // beyond a cap, as on the WebSocket port
    return;
  }
  socket.set_option(tcp::no_delay(true), ec);
  std::make_shared<Session>(std::move(socket), &s, address, buffered)->Run();
}

void WsServer::Publish(const core::EngineOutput& output) {
  if (output.fixes.empty() && output.events.empty() && output.proximity.empty()) return;
  std::lock_guard<std::mutex> lock(impl_->pending_mu);
  auto& pending = impl_->pending_fixes;
  pending.insert(pending.end(), output.fixes.begin(), output.fixes.end());
  if (pending.size() > kMaxPendingFixes) {
    pending.erase(pending.begin(),
                  pending.begin() + static_cast<std::ptrdiff_t>(pending.size() - kMaxPendingFixes));
  }
  impl_->pending_events.insert(impl_->pending_events.end(), output.events.begin(),
                               output.events.end());
  impl_->pending_proximity.insert(impl_->pending_proximity.end(), output.proximity.begin(),
                                  output.proximity.end());
}

void WsServer::PublishMessage(std::string message) {
  std::lock_guard<std::mutex> lock(impl_->pending_mu);
  if (impl_->pending_notices.size() < kMaxPendingFixes)
    impl_->pending_notices.push_back(std::move(message));
}

}  // namespace rtls::server
