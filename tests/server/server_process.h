// The built rtls-server (RTLS_SERVER_BINARY) as a child process on free ports, for the tests that
// need a real process: kill -9, resource limits, another user, LD_PRELOAD (fault_test.cc) and the
// front door's probes with the process's own RSS and file limits (front_door_probe_test.cc).
#pragma once

#include <grp.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "server/httplib_include.h"
#include "test_harness.h"

namespace rtls::server::testing {

#ifdef RTLS_SERVER_BINARY
inline constexpr const char* kServerBinary = RTLS_SERVER_BINARY;
#else
inline constexpr const char* kServerBinary = nullptr;
#endif

struct ChildOptions {
  // > 0: the child's soft RLIMIT_FSIZE (hard stays unlimited, so it can be lifted).
  rlim_t fsize_limit = 0;
  // > 0: the child's soft and hard RLIMIT_NOFILE (so the server cannot raise it).
  rlim_t nofile = 0;
  // >= 0: the child runs as that user (and group), for file permissions a root parent ignores.
  int uid = -1;
  // Set in the child's environment.
  std::vector<std::pair<std::string, std::string>> env;
  // More command-line arguments ("--config", FILE).
  std::vector<std::string> args;
};

// The built rtls-server as a child process, on `site` and `db`, with free ports; killed (SIGKILL)
// and reaped at the end unless Kill or Wait did it before.
class ServerProcess {
 public:
  ServerProcess(const std::string& site, const std::string& db, const ChildOptions& options = {}) {
    if (kServerBinary == nullptr) return;
    // `db`: a file (--db), or a store URI (--store sqlite:FILE | postgresql://...).
    const bool uri = db.rfind("postgresql://", 0) == 0 || db.rfind("sqlite:", 0) == 0;
    std::vector<std::string> args = {kServerBinary, "--site", site, uri ? "--store" : "--db", db};
    args.insert(args.end(), options.args.begin(), options.args.end());
    for (const char* a : {"--port", "0", "--ws-port", "0"}) args.emplace_back(a);
    std::vector<char*> argv;
    for (std::string& a : args) argv.push_back(a.data());
    argv.push_back(nullptr);
    int out[2];
    if (pipe(out) != 0) return;
    pid_ = fork();
    if (pid_ == 0) {
      dup2(out[1], 1);
      dup2(out[1], 2);
      close(out[0]);
      close(out[1]);
      if (options.uid >= 0 &&
          (setgroups(0, nullptr) != 0 || setgid(static_cast<gid_t>(options.uid)) != 0 ||
           setuid(static_cast<uid_t>(options.uid)) != 0)) {
        _exit(126);
      }
      for (const auto& [name, value] : options.env) setenv(name.c_str(), value.c_str(), 1);
      if (options.fsize_limit > 0) {
        // A write past the limit then fails with EFBIG (as a full disk fails with ENOSPC) instead
        // of killing the process with SIGXFSZ; an ignored signal stays ignored across exec.
        signal(SIGXFSZ, SIG_IGN);
        rlimit lim{options.fsize_limit, RLIM_INFINITY};
        setrlimit(RLIMIT_FSIZE, &lim);
      }
      if (options.nofile > 0) {
        rlimit lim{options.nofile, options.nofile};
        setrlimit(RLIMIT_NOFILE, &lim);
      }
      execv(kServerBinary, argv.data());
      _exit(127);
    }
    close(out[1]);
    out_ = fdopen(out[0], "r");
    char line[512];
    while (out_ != nullptr && std::fgets(line, sizeof line, out_) != nullptr) {
      startup_output_ += line;
      // "rtls-server: HTTP on port N, WebSocket on port M ..."
      const char* http = std::strstr(line, "HTTP on port ");
      if (http != nullptr) port_ = std::atoi(http + std::strlen("HTTP on port "));
      const char* ws = std::strstr(line, "WebSocket on port ");
      if (ws != nullptr) ws_port_ = std::atoi(ws + std::strlen("WebSocket on port "));
      if (port_ > 0) break;
    }
    drain_ = std::thread([f = out_] {
      char buf[512];
      while (std::fgets(buf, sizeof buf, f) != nullptr) {
      }
    });
  }
  ~ServerProcess() {
    Kill(SIGKILL);
    if (drain_.joinable()) drain_.join();
    if (out_ != nullptr) std::fclose(out_);
  }
  ServerProcess(const ServerProcess&) = delete;
  ServerProcess& operator=(const ServerProcess&) = delete;

  // Sends `sig` and reaps the child; returns its wait status.
  int Kill(int sig) {
    if (pid_ <= 0) return status_;
    kill(pid_, sig);
    waitpid(pid_, &status_, 0);
    pid_ = -1;
    return status_;
  }
  // Reaps a child that ended by itself (a refused start); returns its wait status.
  int Wait() {
    if (pid_ <= 0) return status_;
    waitpid(pid_, &status_, 0);
    pid_ = -1;
    return status_;
  }
  // Still running (not killed, not reaped, not exited).
  bool Alive() const {
    return pid_ > 0 && ::kill(pid_, 0) == 0 && waitpid(pid_, nullptr, WNOHANG) == 0;
  }
  pid_t pid() const { return pid_; }
  int port() const { return port_; }  // 0: it did not start (see startup_output)
  int ws_port() const { return ws_port_; }
  // What the child printed (stdout and stderr) until it listened or ended.
  const std::string& startup_output() const { return startup_output_; }
  std::unique_ptr<httplib::Client> Client() const {
    auto c = std::make_unique<httplib::Client>("127.0.0.1", port_);
    c->set_connection_timeout(5, 0);
    c->set_read_timeout(10, 0);
    c->set_write_timeout(10, 0);
    return c;
  }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
  int ws_port_ = 0;
  int status_ = 0;
  FILE* out_ = nullptr;
  std::thread drain_;
  std::string startup_output_;
};

}  // namespace rtls::server::testing
