// The front door's probes against the real binary (issue #19): the built rtls-server as a child
// process with a settings file, its RSS, a /healthz watcher, raw requests and frames. Shared by
// front_door_probe_test.cc and front_door_burst_test.cc.
#pragma once

#include <gtest/gtest.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <thread>

#include "raw_client.h"
#include "server_process.h"
#include "test_harness.h"

namespace rtls::server::probe {

using Clock = std::chrono::steady_clock;
using testing::kServerBinary;
using testing::RawClient;
using testing::TempDir;

#if defined(__SANITIZE_ADDRESS__)
// Under ASan (tools/sanitize.sh: the child is the ASan-built server) freed memory waits in ASan's
// quarantine (256 MB) and every allocation has redzones: the memory figures are ASan's (the
// /ws/ingest flood peaked at 551 MB above start there), so the RSS bound is checked by the test
// command's build and only printed here.
inline constexpr bool kUnderAsan = true;
inline constexpr long kRssBoundKb = 0;  // not checked
#else
inline constexpr bool kUnderAsan = false;
inline constexpr long kRssBoundKb = 100 * 1024;  // peak RSS above start
#endif
inline constexpr int kHealthWaitS = 5;  // a /healthz client's patience

inline long ProcKb(pid_t pid, const char* key) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key, 0) == 0) return std::atol(line.c_str() + std::strlen(key));
  }
  return -1;
}

// CPU time (user + system) of `pid`, in clock ticks.
inline long CpuTicks(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::size_t close = text.rfind(')');
  if (close == std::string::npos) return -1;
  std::istringstream fields(text.substr(close + 2));
  std::string f;
  long utime = 0;
  long stime = 0;
  for (int i = 3; fields >> f; ++i) {
    if (i == 14) utime = std::atol(f.c_str());
    if (i == 15) {
      stime = std::atol(f.c_str());
      break;
    }
  }
  return utime + stime;
}

inline int Status(const std::string& response) {
  if (response.rfind("HTTP/1.", 0) != 0 || response.size() < 12) return 0;
  return std::atoi(response.c_str() + 9);
}

inline std::string Body(const std::string& response) {
  const std::size_t p = response.find("\r\n\r\n");
  return p == std::string::npos ? "" : response.substr(p + 4);
}

inline std::string Code(const std::string& response) {
  const nlohmann::json j = nlohmann::json::parse(Body(response), nullptr, false);
  return j.is_object() ? j.value("code", "") : "";
}

// The built rtls-server with a settings file, on free ports, in its own folder.
class Child {
 public:
  explicit Child(const nlohmann::json& config, rlim_t nofile = 0) {
    const std::string site = dir_.path() + "/site.json";
    const std::string conf = dir_.path() + "/server.json";
    std::ofstream(site) << testing::kSiteJson;
    std::ofstream(conf) << config.dump();
    testing::ChildOptions options;
    options.nofile = nofile;
    options.args = {"--config", conf};
    process_ = std::make_unique<testing::ServerProcess>(site, dir_.path() + "/rtls.db", options);
    start_rss_kb_ = ProcKb(pid(), "VmRSS:");
  }

  int http() const { return process_->port(); }
  int ws() const { return process_->ws_port(); }
  pid_t pid() const { return process_->pid(); }
  const std::string& output() const { return process_->startup_output(); }
  // Peak RSS above the RSS at start, kB.
  long PeakAboveStartKb() const { return ProcKb(pid(), "VmHWM:") - start_rss_kb_; }
  bool Alive() const { return process_->Alive(); }

 private:
  TempDir dir_;
  std::unique_ptr<testing::ServerProcess> process_;  // after dir_: killed before the folder goes
  long start_rss_kb_ = 0;
};

// One GET /healthz on a fresh connection; true when answered 200 within kHealthWaitS. The time it
// took, in ms, goes to *ms.
inline bool HealthyNow(int port, long* ms = nullptr) {
  RawClient c(port, kHealthWaitS);
  if (!c.connected()) return false;
  const auto start = Clock::now();
  if (!c.Send("GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"))
    return false;
  const std::string r = c.ReadResponse();
  if (ms != nullptr) {
    *ms = std::chrono::duration_cast<std::chrono::milliseconds>(Clock::now() - start).count();
  }
  return Status(r) == 200;
}

// Probes /healthz every 100 ms while a probe runs; counts the unanswered ones and keeps the
// slowest answer.
class HealthWatch {
 public:
  explicit HealthWatch(int port)
      : thread_([this, port] {
          while (!stop_) {
            long ms = 0;
            if (HealthyNow(port, &ms)) {
              ++ok_;
              slowest_ms_ = std::max<long>(slowest_ms_, ms);
            } else {
              ++unanswered_;
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(100));
          }
        }) {}
  ~HealthWatch() { Stop(); }
  void Stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  int ok() const { return ok_; }
  int unanswered() const { return unanswered_; }
  long slowest_ms() const { return slowest_ms_; }

 private:
  std::atomic<bool> stop_{false};
  std::atomic<int> ok_{0};
  std::atomic<int> unanswered_{0};
  std::atomic<long> slowest_ms_{0};
  std::thread thread_;
};

#define EXPECT_SERVER_HELD(child, watch)                                                     \
  do {                                                                                       \
    (watch).Stop();                                                                          \
    EXPECT_EQ((watch).unanswered(), 0) << "/healthz unanswered or failing during the probe"; \
    EXPECT_GT((watch).ok(), 0);                                                              \
    EXPECT_TRUE(HealthyNow((child).http())) << "/healthz after the probe";                   \
    if (!kUnderAsan) {                                                                       \
      EXPECT_LT((child).PeakAboveStartKb(), kRssBoundKb) << "peak RSS above start, kB";      \
    }                                                                                        \
    std::printf(                                                                             \
        "[ figures  ] peak RSS %ld kB above start; /healthz answered %d times, "             \
        "slowest %ld ms\n",                                                                  \
        (child).PeakAboveStartKb(), (watch).ok(), (watch).slowest_ms());                     \
  } while (0)

inline nlohmann::json BaseConfig() {
  return {{"http", {{"threads", 4}, {"max_threads", 8}, {"read_timeout_s", 2}}}};
}

#define REQUIRE_CHILD(child)                                                        \
  if (kServerBinary == nullptr) GTEST_SKIP() << "built without RTLS_SERVER_BINARY"; \
  ASSERT_GT((child).http(), 0) << (child).output();                                 \
  ASSERT_GT((child).ws(), 0) << (child).output()

inline std::string Post(const std::string& path, const std::string& headers,
                        const std::string& body) {
  return "POST " + path + " HTTP/1.1\r\nHost: 127.0.0.1\r\n" + headers +
         "Content-Length: " + std::to_string(body.size()) + "\r\n\r\n" + body;
}

// A masked client text frame (mask 0, so the payload goes as it is).
inline std::string ClientFrame(const std::string& payload) {
  std::string f(1, static_cast<char>(0x81));
  const std::size_t n = payload.size();
  if (n < 126) {
    f.push_back(static_cast<char>(0x80 | n));
  } else if (n < 65536) {
    f.push_back(static_cast<char>(0x80 | 126));
    f.push_back(static_cast<char>(n >> 8));
    f.push_back(static_cast<char>(n & 0xff));
  } else {
    f.push_back(static_cast<char>(0x80 | 127));
    for (int i = 7; i >= 0; --i) f.push_back(static_cast<char>((n >> (8 * i)) & 0xff));
  }
  f.append(4, '\0');
  return f + payload;
}

}  // namespace rtls::server::probe
