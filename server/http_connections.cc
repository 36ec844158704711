#include "server/http_connections.h"

#include <arpa/inet.h>
#include <malloc.h>
#include <netdb.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <string>
#include <utility>

#include "server/codec.h"

namespace rtls::server {
namespace {

using Clock = std::chrono::steady_clock;

int PollOne(int fd, short events, std::chrono::milliseconds timeout) {
  pollfd p{fd, events, 0};
  const auto deadline = Clock::now() + timeout;
  for (;;) {
    const auto left =
        std::chrono::duration_cast<std::chrono::milliseconds>(deadline - Clock::now());
    const int r = ::poll(&p, 1, static_cast<int>(std::max<std::int64_t>(0, left.count())));
    if (r < 0 && errno == EINTR) continue;
    return r;
  }
}

const char* Reason(int status) {
  switch (status) {
    case 400:
      return "Bad Request";
    case 408:
      return "Request Timeout";
    case 411:
      return "Length Required";
    case 413:
      return "Payload Too Large";
    case 415:
      return "Unsupported Media Type";
    case 417:
      return "Expectation Failed";
    case 421:
      return "Misdirected Request";
    case 431:
      return "Request Header Fields Too Large";
    case 501:
      return "Not Implemented";
    case 503:
      return "Service Unavailable";
    case 505:
      return "HTTP Version Not Supported";
    default:
      return "Error";
  }
}

void IpAndPort(const sockaddr_storage& addr, socklen_t len, std::string& ip, int& port) {
  char host[NI_MAXHOST];
  char serv[NI_MAXSERV];
  if (::getnameinfo(reinterpret_cast<const sockaddr*>(&addr), len, host, sizeof(host), serv,
                    sizeof(serv), NI_NUMERICHOST | NI_NUMERICSERV) == 0) {
    ip = host;
    port = std::atoi(serv);
  }
}

}  // namespace

// ---------------------------------------------------------------------------------------------
// ElasticPool

ElasticPool::ElasticPool(std::size_t min_threads, std::size_t max_threads,
                         std::chrono::milliseconds idle_retire,
                         std::function<void()> before_shutdown)
    : min_threads_(std::max<std::size_t>(1, min_threads)),
      max_threads_(std::max(max_threads, std::max<std::size_t>(1, min_threads))),
      idle_retire_(idle_retire),
      before_shutdown_(std::move(before_shutdown)) {
  std::lock_guard<std::mutex> lock(mu_);
  for (std::size_t i = 0; i < min_threads_; ++i) Spawn();
}

ElasticPool::~ElasticPool() { shutdown(); }

void ElasticPool::Spawn() {
  ++live_;
  std::thread t([this] { Work(); });
  const std::thread::id id = t.get_id();
  threads_.emplace(id, std::move(t));
}

std::vector<std::thread> ElasticPool::TakeRetired() {
  std::vector<std::thread> out;
  for (const std::thread::id& id : retired_) {
    auto it = threads_.find(id);
    if (it == threads_.end()) continue;
    out.push_back(std::move(it->second));
    threads_.erase(it);
  }
  retired_.clear();
  return out;
}

void ElasticPool::enqueue(std::function<void()> fn) {
  std::vector<std::thread> retired;
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (shutdown_) return;  // nothing enqueues after shutdown (the listener and parker are done)
    jobs_.push_back(std::move(fn));
    // Every waiting job beyond the idle workers gets a new worker, up to the maximum.
    if (jobs_.size() > idle_ && live_ < max_threads_) Spawn();
    retired = TakeRetired();
  }
  cv_.notify_one();
  for (std::thread& t : retired) t.join();  // each has left Work() already
}

void ElasticPool::Work() {
  std::unique_lock<std::mutex> lock(mu_);
  for (;;) {
    ++idle_;
    const bool woken =
        cv_.wait_for(lock, idle_retire_, [this] { return shutdown_ || !jobs_.empty(); });
    --idle_;
    if (!jobs_.empty()) {
      std::function<void()> fn = std::move(jobs_.front());
      jobs_.pop_front();
      ++busy_;
      lock.unlock();
      try {
        fn();
      } catch (...) {
        // process_request catches the handlers' exceptions; anything else must not end the worker.
      }
      fn = nullptr;
      lock.lock();
      --busy_;
      continue;
    }
    if (shutdown_) break;
    if (!woken && live_ > min_threads_) {
      --live_;
      retired_.push_back(std::this_thread::get_id());
      return;
    }
  }
  --live_;
}

void ElasticPool::shutdown() {
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (joined_) return;
    joined_ = true;
  }
  if (before_shutdown_) before_shutdown_();
  std::map<std::thread::id, std::thread> threads;
  {
    std::lock_guard<std::mutex> lock(mu_);
    shutdown_ = true;
  }
  cv_.notify_all();
  // Workers drain the queue before leaving; none spawns more once shutdown_ is set.
  for (;;) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      threads.swap(threads_);
      retired_.clear();
    }
    if (threads.empty()) break;
    for (auto& [id, t] : threads) t.join();
    threads.clear();
  }
}

std::size_t ElasticPool::threads() const {
  std::lock_guard<std::mutex> lock(mu_);
  return live_;
}

std::size_t ElasticPool::busy() const {
  std::lock_guard<std::mutex> lock(mu_);
  return busy_;
}

// ---------------------------------------------------------------------------------------------
// Connection: one client socket as an httplib::Stream, with the bytes read ahead. Owned by one
// party at a time (the accepting worker, the parker, or the serving worker); handed over under a
// mutex. The destructor closes the socket.

class Connection final : public httplib::Stream {
 public:
  Connection(int fd, ConnectionServer* owner) : fd_(fd), owner_(owner) {}
  ~Connection() override {
    Release();
    if (fd_ >= 0) {
      ::shutdown(fd_, SHUT_RDWR);
      ::close(fd_);
    }
    owner_->Closed(counted_);
  }

  // The current request's head (complete: called once Advance said kReady).
  std::string_view head() const { return std::string_view(buf_).substr(off_, head_len_); }

  // Gives the socket up (the caller owns it from here) with every unread byte.
  int Detach(std::string* unread) {
    *unread = buf_.substr(off_);
    const int fd = fd_;
    fd_ = -1;
    return fd;
  }
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  bool is_readable() const override {
    return off_ < buf_.size() || PollOne(fd_, POLLIN, owner_->read_timeout_) > 0;
  }

  bool is_writable() const override {
    if (PollOne(fd_, POLLOUT, owner_->write_timeout_) <= 0) return false;
    // Alive unless the peer has closed: readable with nothing to read.
    if (PollOne(fd_, POLLIN, std::chrono::milliseconds(0)) <= 0) return true;
    char c;
    return ::recv(fd_, &c, 1, MSG_PEEK | MSG_DONTWAIT) != 0;
  }

  ssize_t read(char* ptr, size_t size) override {
    if (off_ == buf_.size() && !Fill()) return -1;
    const std::size_t n = std::min(size, buf_.size() - off_);
    std::memcpy(ptr, buf_.data() + off_, n);
    off_ += n;
    if (off_ == buf_.size()) Compact();
    return static_cast<ssize_t>(n);
  }

  ssize_t write(const char* ptr, size_t size) override {
    if (PollOne(fd_, POLLOUT, owner_->write_timeout_) <= 0) return -1;
    return ::send(fd_, ptr, size, MSG_NOSIGNAL);
  }

  void get_remote_ip_and_port(std::string& ip, int& port) const override {
    sockaddr_storage addr{};
    socklen_t len = sizeof(addr);
    if (::getpeername(fd_, reinterpret_cast<sockaddr*>(&addr), &len) == 0)
      IpAndPort(addr, len, ip, port);
  }

  void get_local_ip_and_port(std::string& ip, int& port) const override {
    sockaddr_storage addr{};
    socklen_t len = sizeof(addr);
    if (::getsockname(fd_, reinterpret_cast<sockaddr*>(&addr), &len) == 0)
      IpAndPort(addr, len, ip, port);
  }

  socket_t socket() const override { return fd_; }

  // Reads what the socket holds without waiting, up to a little past what the current request
  // needs (a head: max_head_bytes; an accepted head: its body). False at end of stream or on an
  // error.
  bool ReadAvailable() {
    char chunk[16384];
    const std::size_t want =
        head_complete_ ? head_len_ + body_len_ : owner_->options_.front_door.max_head_bytes + 1;
    for (;;) {
      if (buf_.size() - off_ >= want) return true;
      const ssize_t n = ::recv(fd_, chunk, sizeof(chunk), MSG_DONTWAIT);
      if (n > 0) {
        buf_.append(chunk, static_cast<std::size_t>(n));
        if (static_cast<std::size_t>(n) < sizeof(chunk)) return true;
        continue;
      }
      if (n == 0) return false;
      if (errno == EINTR) continue;
      return errno == EAGAIN || errno == EWOULDBLOCK;
    }
  }

  bool HasBytes() const { return off_ < buf_.size(); }

  enum class Step { kMore, kReady, kRefuse };

  // After a read: kReady once the buffered bytes hold a whole request (its head accepted by the
  // front door and its Content-Length bytes); kRefuse when the front door refuses it (refusal()
  // is the answer); kMore otherwise. Scans each byte of a head once.
  Step Advance(Clock::time_point now) {
    const ConnectionOptions& options = owner_->options_;
    if (!head_complete_) {
      std::size_t end = std::string::npos;
      for (std::size_t i = std::max(off_, scan_); i < buf_.size(); ++i) {
        if (buf_[i] != '\n') continue;
        const std::size_t k = i - off_;  // bytes of this request before i
        if ((k >= 1 && buf_[i - 1] == '\n') ||
            (k >= 3 && buf_[i - 1] == '\r' && buf_[i - 2] == '\n' && buf_[i - 3] == '\r')) {
          end = i + 1;
          break;
        }
      }
      scan_ = buf_.size();
      if (end == std::string::npos) {
        if (buf_.size() - off_ <= options.front_door.max_head_bytes) return Step::kMore;
        return Refusal(
            431,
            "head: no end within " + std::to_string(options.front_door.max_head_bytes) + " bytes",
            "headers_too_large");
      }
      head_complete_ = true;
      head_len_ = end - off_;
      const HeadVerdict verdict =
          CheckHead(std::string_view(buf_).substr(off_, head_len_), options.front_door);
      if (verdict.status != 0) return Refusal(verdict.status, verdict.message, verdict.code);
      body_len_ = verdict.body_bytes;
      if (body_len_ > 0) {
        if (!owner_->ReserveBody(body_len_)) {
          body_len_ = 0;
          return Refusal(503, "body: too many bodies are being received, retry", "busy");
        }
        reserved_ = body_len_;
        body_start_ = now;
        body_deadline_limit_ = now + owner_->read_timeout_ + RateTime(body_len_);
        if (verdict.expect_at != std::string_view::npos) {
          // Answer 100 here (the body is read here), and rename the header so that httplib does
          // not answer it again: "Expect" -> "X-Seen" (same length).
          static constexpr char kContinue[] = "HTTP/1.1 100 Continue\r\n\r\n";
          (void)::send(fd_, kContinue, sizeof(kContinue) - 1, MSG_NOSIGNAL | MSG_DONTWAIT);
          buf_.replace(off_ + verdict.expect_at, 6, "X-Seen");
        }
      }
    }
    const std::size_t have = buf_.size() - off_;
    if (have >= head_len_ + body_len_) return Step::kReady;
    // A body on its way: due at the minimum rate of what has come so far, after the grace.
    const std::size_t got = have - head_len_;
    deadline_ =
        std::min(body_deadline_limit_, body_start_ + owner_->read_timeout_ + RateTime(got + 1));
    park_deadline_ = deadline_;
    in_body_ = true;
    return Step::kMore;
  }

  // The answer of a refused request (head and JSON body; Connection: close).
  const std::string& refusal() const { return refusal_; }

  // Before process_request: the whole request is buffered, so reads no longer wait on deadlines.
  void BeginRequest() {
    deadline_ = {};
    last_used_ = Clock::now();
  }

  // After process_request: the next request's head starts at the first unread byte.
  void EndRequest() {
    head_complete_ = false;
    in_body_ = false;
    head_len_ = 0;
    body_len_ = 0;
    Release();
    scan_ = off_;
    ++served_;
  }

  bool in_body() const { return in_body_; }
  std::size_t request_bytes() const { return head_len_ + body_len_; }

  // Called with the owner's stats: a body too slow (the caller answers 408).
  Step BodyTimedOut() {
    return Refusal(408, "body: slower than http.min_body_rate_bytes_s", "request_timeout");
  }
  std::size_t served() const { return served_; }
  bool timed_out() const { return timed_out_; }

  Clock::time_point deadline_{};  // head deadline while a head is incomplete; {} = none
  bool counted_ = false;          // counted in the owner's open connections
  bool parked_ = false;           // in the parker's list (guarded by the parker's mutex)
  bool idle_keep_alive_ = false;  // parked after a request, nothing of the next one read yet
  Clock::time_point parked_since_{};
  Clock::time_point last_used_ = Clock::now();  // accept, then each request's start
  Clock::time_point park_deadline_{};
  Clock::time_point linger_until_{};  // a refused connection closes by then

 private:
  std::chrono::milliseconds RateTime(std::size_t bytes) const {
    const std::size_t rate = std::max<std::size_t>(1, owner_->options_.min_body_rate);
    return std::chrono::milliseconds(
        static_cast<std::int64_t>(bytes / rate * 1000 + bytes % rate * 1000 / rate));
  }

  Step Refusal(int status, const std::string& message, const std::string& code) {
    const std::string body = ErrorJson(message, code);
    refusal_ = "HTTP/1.1 " + std::to_string(status) + " " + Reason(status) +
               "\r\nContent-Type: application/json\r\nConnection: close\r\nContent-Length: " +
               std::to_string(body.size()) + "\r\n\r\n" + body;
    return Step::kRefuse;
  }

  void Release() {
    if (reserved_ > 0) owner_->ReleaseBody(reserved_);
    reserved_ = 0;
  }

  // Waits (read_timeout, and the head deadline) for bytes and appends them. False on timeout,
  // end of stream or error.
  bool Fill() {
    auto wait = owner_->read_timeout_;
    if (deadline_ != Clock::time_point{}) {
      const auto left =
          std::chrono::duration_cast<std::chrono::milliseconds>(deadline_ - Clock::now());
      if (left.count() <= 0) {
        timed_out_ = true;
        return false;
      }
      wait = std::min(wait, left);
    }
    const int r = PollOne(fd_, POLLIN, wait);
    if (r == 0) timed_out_ = true;
    if (r <= 0) return false;
    char chunk[16384];
    for (;;) {
      const ssize_t n = ::recv(fd_, chunk, sizeof(chunk), MSG_DONTWAIT);
      if (n > 0) {
        buf_.append(chunk, static_cast<std::size_t>(n));
        return true;
      }
      if (n < 0 && errno == EINTR) continue;
      return false;
    }
  }

  void Compact() {
    // A large body's buffer is not kept for the connection's keep-alive life.
    if (buf_.capacity() > (std::size_t{64} << 10)) {
      std::string().swap(buf_);
    } else {
      buf_.clear();
    }
    off_ = 0;
    scan_ = 0;
  }

  int fd_;  // -1 once detached
  ConnectionServer* const owner_;
  std::string buf_;
  std::size_t off_ = 0;
  std::size_t scan_ = 0;
  std::size_t served_ = 0;
  bool head_complete_ = false;
  bool in_body_ = false;
  bool timed_out_ = false;
  std::size_t head_len_ = 0;
  std::size_t body_len_ = 0;
  std::size_t reserved_ = 0;
  Clock::time_point body_start_{};
  Clock::time_point body_deadline_limit_{};
  std::string refusal_;
};

// ---------------------------------------------------------------------------------------------
// Parker: one thread polling every parked connection. Readable: read what came; a complete
// request (head accepted, body buffered) goes to the pool, a refused one is answered and lingers.
// Past its deadline: closed (a body too slow is answered 408 first). Lingering connections (a
// refusal sent, the write side shut) are read and the bytes dropped until the client closes or
// kLinger passes. Thread-safe; Stop() closes what is still parked or lingering.

class Parker {
 public:
  explicit Parker(ConnectionServer* owner) : owner_(owner) {
    wake_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
    thread_ = std::thread([this] { Run(); });
  }
  ~Parker() {
    Stop();
    if (wake_fd_ >= 0) ::close(wake_fd_);
  }

  bool Park(std::shared_ptr<Connection> conn) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (stopping_) return false;
      conn->parked_ = true;
      conn->parked_since_ = Clock::now();
      parked_.push_back(std::move(conn));
    }
    Wake();
    return true;
  }

  // Takes a connection whose refusal was sent (write side shut): closed after kLinger or when
  // the client closes, whichever comes first.
  void Linger(std::shared_ptr<Connection> conn) {
    conn->linger_until_ = Clock::now() + ConnectionServer::kLinger;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (stopping_) return;  // closes here
      lingering_.push_back(std::move(conn));
    }
    Wake();
  }

  // Takes the least recently used parked connection out (the one whose last request, or accept,
  // is oldest; closed on the parker's thread, where it is polled): false when none is parked
  // but those receiving a body. The
  // caller holds the owner's count mutex.
  bool EvictOldest() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      // A connection receiving a body is not evicted (the min rate bounds its stay).
      auto it = parked_.end();
      for (auto c = parked_.begin(); c != parked_.end(); ++c) {
        if ((*c)->in_body()) continue;
        if (it == parked_.end() || (*c)->last_used_ < (*it)->last_used_) it = c;
      }
      if (it == parked_.end()) return false;
      std::shared_ptr<Connection> oldest = std::move(*it);
      parked_.erase(it);
      oldest->parked_ = false;
      oldest->counted_ = false;
      to_close_.push_back(std::move(oldest));
    }
    Wake();
    return true;
  }

  std::size_t parked() const {
    std::lock_guard<std::mutex> lock(mu_);
    return parked_.size();
  }

  void Stop() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (stopping_ && !thread_.joinable()) return;
      stopping_ = true;
    }
    Wake();
    if (thread_.joinable()) thread_.join();
    std::vector<std::shared_ptr<Connection>> drop;
    {
      std::lock_guard<std::mutex> lock(mu_);
      drop.swap(parked_);
      for (auto& c : to_close_) drop.push_back(std::move(c));
      for (auto& c : lingering_) drop.push_back(std::move(c));
      to_close_.clear();
      lingering_.clear();
    }
    drop.clear();  // closes them, outside the lock
  }

 private:
  void Wake() {
    const std::uint64_t one = 1;
    if (::write(wake_fd_, &one, sizeof(one)) < 0) {
      // The counter is full only if nobody reads it: the parker is gone, nothing to wake.
    }
  }

  // Reads and drops what a lingering connection's client sends (at most 1 MiB a round): false
  // when the client has closed or the socket failed.
  static bool Drain(int fd) {
    char sink[16384];
    for (int i = 0; i < 64; ++i) {
      const ssize_t n = ::recv(fd, sink, sizeof(sink), MSG_DONTWAIT);
      if (n > 0) continue;
      if (n == 0) return false;
      if (errno == EINTR) continue;
      return errno == EAGAIN || errno == EWOULDBLOCK;
    }
    return true;
  }

  void Run() {
    std::vector<pollfd> fds;
    std::vector<std::shared_ptr<Connection>> polled;
    std::vector<std::shared_ptr<Connection>> lingered;
    std::vector<std::shared_ptr<Connection>> drop;
    std::vector<std::shared_ptr<Connection>> ready;
    std::vector<std::shared_ptr<Connection>> refused;
    for (;;) {
      Clock::time_point next = Clock::now() + std::chrono::seconds(1);
      {
        std::lock_guard<std::mutex> lock(mu_);
        if (stopping_) return;
        drop.swap(to_close_);
        polled = parked_;
        lingered = lingering_;
      }
      drop.clear();
      fds.assign(1, pollfd{wake_fd_, POLLIN, 0});
      for (const auto& c : polled) {
        fds.push_back(pollfd{c->socket(), POLLIN, 0});
        next = std::min(next, c->park_deadline_);
      }
      for (const auto& c : lingered) {
        fds.push_back(pollfd{c->socket(), POLLIN, 0});
        next = std::min(next, c->linger_until_);
      }
      const auto wait = std::chrono::duration_cast<std::chrono::milliseconds>(next - Clock::now());
      const int r = ::poll(fds.data(), fds.size(),
                           static_cast<int>(std::max<std::int64_t>(0, wait.count()) + 1));
      if (r < 0 && errno != EINTR) continue;
      if (fds[0].revents != 0) {
        std::uint64_t n;
        while (::read(wake_fd_, &n, sizeof(n)) > 0) {
        }
      }
      const Clock::time_point now = Clock::now();
      {
        std::lock_guard<std::mutex> lock(mu_);
        for (std::size_t i = 0; i < polled.size(); ++i) {
          Connection& c = *polled[i];
          if (!c.parked_) continue;  // evicted meanwhile
          bool remove = false;
          if (fds[i + 1].revents != 0) {
            const bool had_bytes = c.HasBytes();
            if (!c.ReadAvailable()) {
              remove = true;  // closed by the client, or an error
            } else {
              if (!had_bytes && c.HasBytes() && c.idle_keep_alive_) {
                // The next request began: its head is due within read_timeout.
                c.idle_keep_alive_ = false;
                c.deadline_ = now + owner_->read_timeout_;
                c.park_deadline_ = c.deadline_;
              }
              const Connection::Step step = c.Advance(now);
              if (step == Connection::Step::kReady) {
                remove = true;
                ready.push_back(polled[i]);
              } else if (step == Connection::Step::kRefuse) {
                remove = true;
                refused.push_back(polled[i]);
              }
            }
          }
          if (!remove && now >= c.park_deadline_) {
            remove = true;
            if (c.idle_keep_alive_) {
              owner_->idle_closed_.fetch_add(1, std::memory_order_relaxed);
            } else if (c.in_body()) {
              owner_->body_timeouts_.fetch_add(1, std::memory_order_relaxed);
              c.BodyTimedOut();
              refused.push_back(polled[i]);
            } else {
              owner_->timed_out_.fetch_add(1, std::memory_order_relaxed);
            }
          }
          if (remove) {
            c.parked_ = false;
            parked_.erase(std::find(parked_.begin(), parked_.end(), polled[i]));
          }
        }
        const std::size_t base = polled.size() + 1;
        for (std::size_t i = 0; i < lingered.size(); ++i) {
          Connection& c = *lingered[i];
          const bool open = fds[base + i].revents == 0 || Drain(c.socket());
          if (!open || now >= c.linger_until_) {
            lingering_.erase(std::find(lingering_.begin(), lingering_.end(), lingered[i]));
          }
        }
      }
      polled.clear();  // the ones removed and not ready close here, outside the lock
      lingered.clear();
      for (auto& c : ready) owner_->Dispatch(std::move(c));
      ready.clear();
      for (auto& c : refused) owner_->Reject(std::move(c));
      refused.clear();
    }
  }

  ConnectionServer* const owner_;
  int wake_fd_ = -1;
  mutable std::mutex mu_;
  std::vector<std::shared_ptr<Connection>> parked_;
  std::vector<std::shared_ptr<Connection>> lingering_;
  std::vector<std::shared_ptr<Connection>> to_close_;
  bool stopping_ = false;
  std::thread thread_;
};

// ---------------------------------------------------------------------------------------------
// ConnectionServer

void ConnectionServer::ApplyListenBacklog() {
  if (svr_sock_ != INVALID_SOCKET) (void)::listen(svr_sock_, options_.listen_backlog);
}

ConnectionServer::ConnectionServer(ConnectionOptions options) : options_(options) {
  new_task_queue = [this]() -> httplib::TaskQueue* {
    // Listening starts: read httplib's settings and start the parker.
    read_timeout_ = std::chrono::milliseconds(read_timeout_sec_ * 1000 + read_timeout_usec_ / 1000);
    write_timeout_ =
        std::chrono::milliseconds(write_timeout_sec_ * 1000 + write_timeout_usec_ / 1000);
    keep_alive_timeout_ = std::chrono::milliseconds(keep_alive_timeout_sec_ * 1000);
    keep_alive_max_ = std::max<std::size_t>(1, keep_alive_max_count_);
    parker_ = std::make_unique<Parker>(this);
    auto* pool = new ElasticPool(options_.threads, options_.max_threads, kThreadIdleRetire, [this] {
      parker_->Stop();
      pool_.store(nullptr);
    });
    pool_.store(pool);
    return pool;
  };
}

ConnectionServer::~ConnectionServer() {
  if (parker_) parker_->Stop();
}

ConnectionStats ConnectionServer::stats() const {
  ConnectionStats s;
  {
    std::lock_guard<std::mutex> lock(count_mu_);
    s.open = open_;
  }
  if (parker_) s.parked = parker_->parked();
  if (ElasticPool* pool = pool_.load()) {
    s.threads = pool->threads();
    s.busy = pool->busy();
  }
  s.accepted = accepted_.load(std::memory_order_relaxed);
  s.refused = refused_.load(std::memory_order_relaxed);
  s.evicted = evicted_.load(std::memory_order_relaxed);
  s.timed_out = timed_out_.load(std::memory_order_relaxed);
  s.idle_closed = idle_closed_.load(std::memory_order_relaxed);
  s.front_door_refused = front_door_refused_.load(std::memory_order_relaxed);
  s.body_timeouts = body_timeouts_.load(std::memory_order_relaxed);
  s.pending_body_bytes = pending_body_bytes_.load(std::memory_order_relaxed);
  return s;
}

bool ConnectionServer::ReserveBody(std::size_t bytes) {
  std::size_t current = pending_body_bytes_.load(std::memory_order_relaxed);
  do {
    if (current + bytes > options_.max_pending_body_bytes) return false;
  } while (!pending_body_bytes_.compare_exchange_weak(current, current + bytes,
                                                      std::memory_order_relaxed));
  return true;
}

void ConnectionServer::ReleaseBody(std::size_t bytes) {
  pending_body_bytes_.fetch_sub(bytes, std::memory_order_relaxed);
}

void ConnectionServer::Reject(std::shared_ptr<Connection> conn) {
  front_door_refused_.fetch_add(1, std::memory_order_relaxed);
  const std::string& answer = conn->refusal();
  // Small, into an empty send buffer: one non-blocking send (a client that does not read loses it).
  (void)::send(conn->socket(), answer.data(), answer.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
  ::shutdown(conn->socket(), SHUT_WR);
  parker_->Linger(std::move(conn));
}

void ConnectionServer::Closed(bool counted) {
  if (!counted) return;
  std::lock_guard<std::mutex> lock(count_mu_);
  --open_;
}

bool ConnectionServer::process_and_close_socket(socket_t sock) {
  // Runs on a worker for each accepted socket. Room first: beyond max_connections the
  // longest-parked connection makes way; with none parked the new one is refused.
  accepted_.fetch_add(1, std::memory_order_relaxed);
  {
    std::unique_lock<std::mutex> lock(count_mu_);
    if (open_ >= options_.max_connections) {
      if (parker_->EvictOldest()) {
        --open_;
        evicted_.fetch_add(1, std::memory_order_relaxed);
      } else {
        lock.unlock();
        Refuse(sock);
        return false;
      }
    }
    ++open_;
  }
  auto conn = std::make_shared<Connection>(sock, this);
  conn->counted_ = true;
  conn->deadline_ = Clock::now() + read_timeout_;  // the first head is due within read_timeout
  conn->park_deadline_ = conn->deadline_;
  if (!conn->ReadAvailable()) return false;
  switch (conn->Advance(Clock::now())) {
    case Connection::Step::kReady:
      Serve(std::move(conn));
      break;
    case Connection::Step::kRefuse:
      Reject(std::move(conn));
      break;
    case Connection::Step::kMore:
      Park(std::move(conn), false);
      break;
  }
  return true;
}

bool ConnectionServer::Park(std::shared_ptr<Connection> conn, bool idle_keep_alive) {
  conn->idle_keep_alive_ = idle_keep_alive;
  if (idle_keep_alive) {
    conn->deadline_ = {};
    conn->park_deadline_ = Clock::now() + keep_alive_timeout_;
  }
  return parker_->Park(std::move(conn));
}

void ConnectionServer::Dispatch(std::shared_ptr<Connection> conn) {
  ElasticPool* pool = pool_.load();
  if (pool == nullptr) return;
  pool->enqueue([this, conn]() mutable { Serve(std::move(conn)); });
}

static bool IsRequestFor(std::string_view head, const std::string& path) {
  if (path.empty() || head.substr(0, 4) != "GET ") return false;
  head.remove_prefix(4);
  if (head.substr(0, path.size()) != path || head.size() == path.size()) return false;
  const char next = head[path.size()];
  return next == ' ' || next == '?';
}

void ConnectionServer::Serve(std::shared_ptr<Connection> conn) {
  for (;;) {
    if (svr_sock_ == INVALID_SOCKET) return;  // stopping: the connection closes
    if (options_.upgrade && IsRequestFor(conn->head(), options_.upgrade_path)) {
      std::string unread;
      const int fd = conn->Detach(&unread);
      options_.upgrade(fd, std::move(unread));
      return;
    }
    conn->BeginRequest();
    const bool last = conn->served() + 1 >= keep_alive_max_;
    bool closed = false;
    const Clock::time_point started = Clock::now();
    const bool ok = process_request(*conn, last, closed, nullptr);
    if (options_.on_request_seconds) {
      options_.on_request_seconds(std::chrono::duration<double>(Clock::now() - started).count());
    }
    // A large body's copies (httplib's, the decoder's) are freed by now: give the pages back, or
    // glibc keeps them (issue #19: RSS stayed at its peak after bursts).
    if (conn->request_bytes() > kTrimAfterBytes) malloc_trim(0);
    conn->EndRequest();
    if (conn->timed_out()) timed_out_.fetch_add(1, std::memory_order_relaxed);
    if (!ok || closed || last || conn->timed_out()) return;
    if (!conn->ReadAvailable()) return;
    if (!conn->HasBytes()) {
      Park(std::move(conn), true);
      return;
    }
    const Clock::time_point now = Clock::now();
    conn->deadline_ = now + read_timeout_;  // the next head's deadline (a body's replaces it)
    conn->park_deadline_ = conn->deadline_;
    const Connection::Step step = conn->Advance(now);
    if (step == Connection::Step::kReady) continue;  // pipelined
    if (step == Connection::Step::kRefuse) {
      Reject(std::move(conn));
    } else {
      Park(std::move(conn), false);
    }
    return;
  }
}

void ConnectionServer::Refuse(socket_t sock) {
  refused_.fetch_add(1, std::memory_order_relaxed);
  const std::string body = ErrorJson("connections: more than http.max_connections are busy, retry",
                                     "too_many_connections");
  const std::string head =
      "HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\n"
      "Retry-After: 1\r\nConnection: close\r\nContent-Length: " +
      std::to_string(body.size()) + "\r\n\r\n";
  const std::string answer = head + body;
  if (PollOne(sock, POLLOUT, write_timeout_) > 0) {
    (void)::send(sock, answer.data(), answer.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
  }
  // Half-close and read what the client sent for a moment, so that closing does not reset the
  // connection before the client has read the answer.
  ::shutdown(sock, SHUT_WR);
  char sink[4096];
  const auto until = Clock::now() + std::chrono::milliseconds(200);
  while (Clock::now() < until && PollOne(sock, POLLIN, std::chrono::milliseconds(50)) > 0) {
    if (::recv(sock, sink, sizeof(sink), MSG_DONTWAIT) <= 0) break;
  }
  ::close(sock);
}

}  // namespace rtls::server
