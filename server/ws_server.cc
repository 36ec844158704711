#include "server/ws_server.h"

#include <atomic>
#include <chrono>
#include <cstdio>
#include <deque>
#include <future>
#include <mutex>
#include <optional>
#include <set>
#include <thread>
#include <utility>
#include <vector>

#include <boost/asio/ip/tcp.hpp>
#include <boost/asio/post.hpp>
#include <boost/asio/steady_timer.hpp>
#include <boost/asio/strand.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>

#include "core/fix_json.h"
#include "server/codec.h"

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

std::string FixesMessage(const char* type, const std::vector<const core::Fix*>& fixes) {
  std::string out;
  out.reserve(32 + 300 * fixes.size());  // ~270 B a fix: one allocation for a 100 ms batch
  out += "{\"type\":\"";
  out += type;
  out += "\",\"fixes\":[";
  bool first = true;
  for (const core::Fix* f : fixes) {
    if (!first) out.push_back(',');
    first = false;
    core::AppendFixJson(*f, &out);
  }
  out += "]}";
  return out;
}

std::string ZoneMessage(const core::ZoneEvent& e) {
  std::string out = "{\"type\":\"zone\",\"tag\":";
  core::AppendJsonString(e.tag, &out);
  out += ",\"zone\":";
  core::AppendJsonString(e.zone, &out);
  out += e.enter ? ",\"event\":\"enter\",\"t\":" : ",\"event\":\"exit\",\"t\":";
  core::AppendJsonNumber(e.t, &out);
  out.push_back('}');
  return out;
}

// One live batch, shared by every session's strand.
struct LiveBatch {
  std::vector<core::Fix> fixes;
  std::vector<core::ZoneEvent> events;
  Message all_fixes;                 // the batch for unsubscribed clients; null when no fixes
  std::vector<Message> all_events;   // one message per event
  std::vector<Message> notices;      // for every client (PublishMessage)
};

}  // namespace

namespace {

class Session : public std::enable_shared_from_this<Session> {
 public:
  enum class Kind { kUnknown, kLive, kIngest };

  Session(tcp::socket socket, WsServer::Impl* server);
  ~Session();

  void Run();
  // Thread safe: hop onto the session's strand.
  void DeliverBatch(std::shared_ptr<const LiveBatch> batch);
  void DeliverMessage(Message message);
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
  std::optional<std::set<std::string>> filter_;  // subscribe: only these tags
};

}  // namespace

struct WsServer::Impl {
  Impl(WsServerOptions o, const Authorizer* a, const Ingestor* i, const Pipeline* p, Metrics* m)
      : options(std::move(o)), auth(a), ingestor(i), pipeline(p), metrics(m),
        acceptor(net::make_strand(ioc)), batch_timer(ioc), ping_timer(ioc) {}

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
  std::vector<std::thread> threads;
  int port = 0;
  bool started = false;
  std::atomic<bool> stopping{false};

  std::mutex sessions_mu;
  std::vector<std::weak_ptr<Session>> sessions;

  std::mutex pending_mu;
  std::vector<core::Fix> pending_fixes;
  std::vector<core::ZoneEvent> pending_events;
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
      } else {
        socket.set_option(tcp::no_delay(true), ec);
        std::make_shared<Session>(std::move(socket), this)->Run();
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
      auto ping = std::make_shared<const std::string>("{\"type\":\"ping\"}");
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
      for (std::string& n : pending_notices) batch->notices.push_back(std::make_shared<const std::string>(std::move(n)));
      pending_notices.clear();
    }
    if (batch->fixes.empty() && batch->events.empty() && batch->notices.empty()) return;
    if (!batch->fixes.empty()) {
      std::vector<const core::Fix*> all;
      all.reserve(batch->fixes.size());
      for (const core::Fix& f : batch->fixes) all.push_back(&f);
      batch->all_fixes = std::make_shared<const std::string>(FixesMessage("fixes", all));
    }
    for (const core::ZoneEvent& e : batch->events) {
      batch->all_events.push_back(std::make_shared<const std::string>(ZoneMessage(e)));
    }
    std::shared_ptr<const LiveBatch> shared = batch;
    for (auto& s : Live()) {
      if (s->kind() == Session::Kind::kLive) s->DeliverBatch(shared);
    }
  }
};

namespace {

Session::Session(tcp::socket socket, WsServer::Impl* server)
    : ws_(std::move(socket)), server_(server) {}

Session::~Session() {
  if (counted_) server_->metrics->ws_clients.fetch_sub(1, std::memory_order_relaxed);
}

void Session::Run() {
  beast::get_lowest_layer(ws_).expires_after(std::chrono::seconds(10));
  http::async_read(ws_.next_layer(), buffer_, req_,
                   [self = shared_from_this()](beast::error_code ec, std::size_t) {
                     self->OnRequest(ec);
                   });
}

void Session::Reject(http::status status, std::string body) {
  res_.emplace(status, req_.version());
  res_->set(http::field::content_type, "application/json");
  res_->keep_alive(false);
  res_->body() = std::move(body);
  res_->prepare_payload();
  http::async_write(ws_.next_layer(), *res_,
                    [self = shared_from_this()](beast::error_code, std::size_t) {
                      beast::error_code ignored;
                      beast::get_lowest_layer(self->ws_).socket().shutdown(
                          tcp::socket::shutdown_send, ignored);
                    });
}

void Session::OnRequest(beast::error_code ec) {
  if (ec) return;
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
  } else {
    return Reject(http::status::not_found,
                  ErrorJson("path: " + path + " is not served here (/ws/live, /ws/ingest)", "not_found"));
  }
  if (!websocket::is_upgrade(req_)) {
    return Reject(http::status::upgrade_required,
                  ErrorJson("Upgrade: " + path + " is a WebSocket endpoint", "upgrade_required"));
  }
  std::string token(BearerToken(std::string(req_[http::field::authorization])));
  if (token.empty()) token = QueryValue(query, "token");
  const AuthResult auth = server_->auth->Check(access, token);
  if (auth != AuthResult::kOk) {
    server_->metrics->auth_failures.fetch_add(1, std::memory_order_relaxed);
    return Reject(AuthStatus(auth) == 403 ? http::status::forbidden : http::status::unauthorized,
                  AuthErrorJson(auth));
  }
  beast::get_lowest_layer(ws_).expires_never();
  ws_.set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
  ws_.read_message_max(server_->options.max_frame_bytes);
  ws_.async_accept(req_, [self = shared_from_this()](beast::error_code e) { self->OnAccept(e); });
}

void Session::OnAccept(beast::error_code ec) {
  if (ec) return;
  counted_ = true;
  server_->metrics->ws_clients.fetch_add(1, std::memory_order_relaxed);
  server_->metrics->ws_connections.fetch_add(1, std::memory_order_relaxed);
  server_->Register(shared_from_this());
  if (kind_ == Kind::kLive) SendSnapshot();
  DoRead();
}

void Session::SendSnapshot() {
  const std::vector<core::Fix> latest = server_->pipeline->LatestFixes();
  std::vector<const core::Fix*> chosen;
  for (const core::Fix& f : latest) {
    if (Wants(f.tag)) chosen.push_back(&f);
  }
  Enqueue(std::make_shared<const std::string>(FixesMessage("snapshot", chosen)));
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
    } else {
      IngestReply reply = server_->ingestor->Handle(message, false);
      Enqueue(std::make_shared<const std::string>(std::move(reply.body)));
    }
  } else if (text) {
    HandleLiveText(message);
  }
  if (!closed_) DoRead();
}

void Session::HandleLiveText(const std::string& text) {
  const nlohmann::json msg = nlohmann::json::parse(text, nullptr, false);
  if (msg.is_discarded() || !msg.is_object()) {
    return Enqueue(std::make_shared<const std::string>(ErrorJson("message: not JSON", "invalid_json")));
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
  } else {
    std::set<std::string> wanted;
    for (std::size_t i = 0; i < tags->size(); ++i) {
      const auto& t = (*tags)[i];
      if (!t.is_string() || !core::IsValidId(t.get<std::string>())) {
        return Enqueue(std::make_shared<const std::string>(ErrorJson(
            "tags[" + std::to_string(i) + "]: expected a tag id", "invalid_message")));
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
          self->Enqueue(std::make_shared<const std::string>(FixesMessage("fixes", chosen)));
        }
      }
    }
    for (std::size_t i = 0; i < batch->events.size(); ++i) {
      if (self->Wants(batch->events[i].tag)) self->Enqueue(batch->all_events[i]);
    }
    for (const auto& n : batch->notices) self->Enqueue(n);
  });
}

void Session::DeliverMessage(Message message) {
  net::post(ws_.get_executor(), [self = shared_from_this(), message = std::move(message)] {
    self->Enqueue(message);
  });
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
  ws_.async_write(net::buffer(*queue_.front()),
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
    queue_.pop_front();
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
    s.batch_timer.cancel();
    s.ping_timer.cancel();
    for (auto& session : s.Live()) session->Close();
    done->set_value();
  });
  closed.wait_for(std::chrono::seconds(2));
  s.ioc.stop();
  for (auto& t : s.threads) t.join();
  s.threads.clear();
}

int WsServer::port() const { return impl_->port; }

void WsServer::Publish(const core::EngineOutput& output) {
  if (output.fixes.empty() && output.events.empty()) return;
  std::lock_guard<std::mutex> lock(impl_->pending_mu);
  auto& pending = impl_->pending_fixes;
  pending.insert(pending.end(), output.fixes.begin(), output.fixes.end());
  if (pending.size() > kMaxPendingFixes) {
    pending.erase(pending.begin(), pending.begin() + static_cast<std::ptrdiff_t>(pending.size() - kMaxPendingFixes));
  }
  impl_->pending_events.insert(impl_->pending_events.end(), output.events.begin(), output.events.end());
}

void WsServer::PublishMessage(std::string message) {
  std::lock_guard<std::mutex> lock(impl_->pending_mu);
  if (impl_->pending_notices.size() < kMaxPendingFixes) impl_->pending_notices.push_back(std::move(message));
}

}  // namespace rtls::server
