// Connection handling under the REST server (internal to server/: includes httplib.h).
//
// Why: cpp-httplib 0.11's own loop keeps one pool thread per connection for the connection's whole
// keep-alive life, and it times reads out per read() call. So N idle keep-alive clients starve a
// pool of N threads (measured: 8 workers, 8 idle clients, a 9th request waited 8 s), and a client
// that trickles one header byte every few seconds is never cut. The design here:
//  - ConnectionServer overrides httplib::Server's virtual process_and_close_socket and runs the
//    keep-alive loop itself around httplib's protected process_request (parsing, routing and
//    answers stay httplib's).
//  - A connection holds a worker thread only while a request is being processed. Until a request
//    head (request line and headers) is complete, and between keep-alive requests, it is parked on
//    one poll() thread that reads what arrives into the connection's buffer. Idle connections and
//    slowloris clients therefore cost a file descriptor and a buffer, never a thread.
//  - Deadlines while parked: a new connection must deliver a whole request head within
//    read_timeout of its accept (one that sends nothing is cut then); an idle keep-alive
//    connection is closed after keep_alive_timeout; once the next request's first byte arrives its
//    head must be complete within read_timeout. The body is read by the worker, each read within
//    read_timeout of the last (httplib's rule); responses are written with write_timeout.
//  - Workers (ElasticPool): `threads` are kept ready; when every worker is busy the pool grows up
//    to `max_threads`; an extra worker idle for kThreadIdleRetire retires.
//  - At most `max_connections` open connections: a new one beyond it closes the longest-parked
//    connection (idle keep-alive, or one still sending its head); when none is parked, every one
//    being busy, the new one is answered 503 and closed.
//  - The front door (front_door.h, issue #19): each complete head is checked before httplib sees
//    it; a refused one is answered here (400/411/413/415/421/431/501/505, with Connection: close)
//    and the connection lingers briefly on the parker (reading and dropping what the client still
//    sends, so that it reads the answer) before it closes. A head that grows past max_head_bytes
//    without ending is 431. An accepted request with a body stays parked until its Content-Length
//    bytes are buffered, so a worker never waits on a body: the body must keep up a minimum rate
//    (min_body_rate bytes/s after a read_timeout grace; else 408), and the bodies being buffered
//    may announce at most max_pending_body_bytes in all (else 503). httplib then parses a request
//    that is wholly in memory, of a length it was told.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "server/front_door.h"
#include "server/httplib_include.h"

namespace rtls::server {

// A TaskQueue whose thread count follows the load: `min_threads` always, up to `max_threads`
// while jobs wait and no worker is free; a worker above the minimum idle for `idle_retire`
// exits. Thread-safe.
class ElasticPool final : public httplib::TaskQueue {
 public:
  ElasticPool(std::size_t min_threads, std::size_t max_threads,
              std::chrono::milliseconds idle_retire,
              std::function<void()> before_shutdown = nullptr);
  ~ElasticPool() override;
  ElasticPool(const ElasticPool&) = delete;
  ElasticPool& operator=(const ElasticPool&) = delete;

  void enqueue(std::function<void()> fn) override;
  // Runs `before_shutdown`, then finishes the queued jobs and joins every worker.
  void shutdown() override;

  std::size_t threads() const;  // live workers
  std::size_t busy() const;     // workers running a job

 private:
  void Work();
  void Spawn();                            // mu_ held
  std::vector<std::thread> TakeRetired();  // mu_ held

  const std::size_t min_threads_;
  const std::size_t max_threads_;
  const std::chrono::milliseconds idle_retire_;
  std::function<void()> before_shutdown_;
  mutable std::mutex mu_;
  std::condition_variable cv_;
  std::deque<std::function<void()>> jobs_;
  std::map<std::thread::id, std::thread> threads_;
  std::vector<std::thread::id> retired_;
  std::size_t live_ = 0;
  std::size_t idle_ = 0;
  std::size_t busy_ = 0;
  bool shutdown_ = false;
  bool joined_ = false;
};

struct ConnectionOptions {
  std::size_t threads = 16;      // workers kept ready
  std::size_t max_threads = 64;  // workers at most (at least `threads`)
  std::size_t max_connections = 512;
  FrontDoorLimits front_door;
  std::size_t min_body_rate = 16384;                // bytes/s a body must keep up after the grace
  std::size_t max_pending_body_bytes = 256u << 20;  // announced bodies being buffered, in all
  int listen_backlog = 1024;                        // httplib's compiled-in backlog is 5
  // Called on the worker after each request with its processing time (handler and answer), s.
  std::function<void(double)> on_request_seconds;
  // A request for `upgrade_path` (GET, any query; "": none) leaves this server once its head has
  // passed the front door: `upgrade` gets the socket (its owner from then on) and every byte read
  // from it so far (the head, and whatever followed). The omlox WebSocket (/v2/ws/socket) shares
  // the HTTP port this way (WsServer::Adopt).
  std::string upgrade_path;
  std::function<void(int fd, std::string buffered)> upgrade;
};

struct ConnectionStats {
  std::size_t open = 0;          // open connections (busy and parked)
  std::size_t parked = 0;        // waiting for a request head, holding no thread
  std::size_t threads = 0;       // workers alive
  std::size_t busy = 0;          // workers processing a request
  std::int64_t accepted = 0;     // connections accepted in total
  std::int64_t refused = 0;      // answered 503 for max_connections, all busy
  std::int64_t evicted = 0;      // parked connections closed to make room for a new one
  std::int64_t timed_out = 0;    // closed for read_timeout (head too slow, or nothing sent)
  std::int64_t idle_closed = 0;  // idle keep-alive connections closed after keep_alive_timeout
  std::int64_t front_door_refused = 0;  // heads refused by the front door (4xx/5xx and close)
  std::int64_t body_timeouts = 0;       // bodies below the minimum rate (408)
  std::size_t pending_body_bytes = 0;   // announced bytes of the bodies being buffered
};

class Connection;
class Parker;

// httplib::Server with the connection handling described above. The keep-alive and timeout values
// are httplib's own setters' (set_keep_alive_timeout, set_read_timeout, ...), read when listening
// starts.
class ConnectionServer final : public httplib::Server {
 public:
  explicit ConnectionServer(ConnectionOptions options);
  // After bind_to_port, before listen_after_bind, on the same thread: the socket listens with
  // httplib's compiled-in backlog of 5; listen() again sets ours. (On the listening thread it
  // raced with stop()'s close of the socket, TSan.)
  void ApplyListenBacklog();
  ~ConnectionServer() override;

  ConnectionStats stats() const;

  static constexpr std::chrono::milliseconds kThreadIdleRetire{10000};
  static constexpr std::chrono::milliseconds kLinger{1000};  // a refused connection, at most
  // After a request of more bytes than this the freed memory is given back (malloc_trim).
  static constexpr std::size_t kTrimAfterBytes = std::size_t{1} << 20;

 private:
  friend class Connection;
  friend class Parker;

  bool process_and_close_socket(socket_t sock) override;
  void Serve(std::shared_ptr<Connection> conn);
  // Hands `conn` to the parker; false when it is stopping (the caller drops the connection).
  bool Park(std::shared_ptr<Connection> conn, bool idle_keep_alive);
  void Dispatch(std::shared_ptr<Connection> conn);
  void Refuse(socket_t sock);
  // Sends the connection's refusal and hands it to the parker to linger and close.
  void Reject(std::shared_ptr<Connection> conn);
  void Closed(bool counted);  // a Connection's destructor
  bool ReserveBody(std::size_t bytes);
  void ReleaseBody(std::size_t bytes);

  const ConnectionOptions options_;
  std::unique_ptr<Parker> parker_;
  std::atomic<ElasticPool*> pool_{nullptr};
  std::chrono::milliseconds read_timeout_{5000};
  std::chrono::milliseconds write_timeout_{5000};
  std::chrono::milliseconds keep_alive_timeout_{5000};
  std::size_t keep_alive_max_ = 100;

  mutable std::mutex count_mu_;  // guards open_ (with the parker's list, see Parker::Evict)
  std::size_t open_ = 0;
  std::atomic<std::int64_t> accepted_{0};
  std::atomic<std::int64_t> refused_{0};
  std::atomic<std::int64_t> evicted_{0};
  std::atomic<std::int64_t> timed_out_{0};
  std::atomic<std::int64_t> idle_closed_{0};
  std::atomic<std::int64_t> front_door_refused_{0};
  std::atomic<std::int64_t> body_timeouts_{0};
  std::atomic<std::size_t> pending_body_bytes_{0};
};

}  // namespace rtls::server
