// A pool of connections for a store's readers (internal to db/): opened on demand, up to `size`,
// kept for the pool's life; a Lease borrows one for a scope, and a scope without a free one
// waits. A connection is opened outside the pool's lock (a PostgreSQL connect takes a round trip
// or a timeout); one that fails to open gives its slot back. Thread safe.
#pragma once

#include <algorithm>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <utility>
#include <vector>

namespace rtls::db {

template <typename Conn>
class ConnectionPool {
 public:
  // `open` makes a connection (it may throw; the Lease that asked then throws the same).
  ConnectionPool(int size, std::function<std::unique_ptr<Conn>()> open)
      : size_(std::max(1, size)), open_(std::move(open)) {}

  class Lease {
   public:
    explicit Lease(ConnectionPool* pool) : pool_(pool), conn_(pool->Acquire()) {}
    ~Lease() { pool_->Release(conn_); }
    Lease(const Lease&) = delete;
    Lease& operator=(const Lease&) = delete;
    Conn& operator*() const { return *conn_; }
    Conn* operator->() const { return conn_; }

   private:
    ConnectionPool* pool_;
    Conn* conn_;
  };

 private:
  Conn* Acquire() {
    std::unique_lock<std::mutex> lock(mu_);
    for (;;) {
      if (!free_.empty()) {
        Conn* conn = free_.back();
        free_.pop_back();
        return conn;
      }
      if (opened_ < size_) {
        ++opened_;  // the slot is taken while the connection opens
        lock.unlock();
        std::unique_ptr<Conn> conn;
        try {
          conn = open_();
        } catch (...) {
          lock.lock();
          --opened_;
          lock.unlock();
          cv_.notify_one();
          throw;
        }
        lock.lock();
        all_.push_back(std::move(conn));
        return all_.back().get();
      }
      cv_.wait(lock);
    }
  }

  void Release(Conn* conn) {
    {
      std::lock_guard<std::mutex> lock(mu_);
      free_.push_back(conn);
    }
    cv_.notify_one();
  }

  const int size_;
  const std::function<std::unique_ptr<Conn>()> open_;
  std::mutex mu_;
  std::condition_variable cv_;
  int opened_ = 0;  // connections open or opening (<= size_)
  std::vector<std::unique_ptr<Conn>> all_;
  std::vector<Conn*> free_;
};

}  // namespace rtls::db
