// A nats-server of the test's own on loopback: random client (and MQTT) ports, JetStream in a
// temporary folder, `server_name` set (JetStream and MQTT need one). Started by the constructor,
// killed and its folder removed by the destructor. Tests skip with why() when nats-server (Debian
// package nats-server) is absent:
//   NatsServer nats;
//   if (!nats.ok()) GTEST_SKIP() << nats.why();
//   ... nats.url() ("nats://127.0.0.1:PORT"), nats.mqtt_port() ...
#pragma once

#include <signal.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

namespace rtls::bus::testing {

class NatsServer {
 public:
  // `mqtt`: also open the MQTT listener (CONTRACT.md section 9).
  explicit NatsServer(bool mqtt = false) {
    const char* candidates[] = {"/usr/sbin/nats-server", "/usr/bin/nats-server"};
    for (const char* c : candidates) {
      if (access(c, X_OK) == 0) binary_ = c;
    }
    if (binary_.empty()) {
      why_ =
          "nats-server is not installed (Debian package nats-server; tools/setup.sh installs it)";
      return;
    }
    std::string pattern = (std::filesystem::temp_directory_path() / "rtls_nats_XXXXXX").string();
    if (mkdtemp(pattern.data()) == nullptr) {
      why_ = "mkdtemp failed";
      return;
    }
    dir_ = pattern;
    static std::atomic<int> n{0};
    {
      std::ofstream conf(dir_ + "/nats.conf");
      conf << "server_name: rtls_test_" << getpid() << "_" << ++n << "\n"
           << "listen: 127.0.0.1:-1\n"
           << "jetstream { store_dir: \"" << dir_ << "/js\" }\n";
      if (mqtt) conf << "mqtt { listen: 127.0.0.1:-1 }\n";
    }
    Start();
  }
  ~NatsServer() {
    Kill();
    if (!dir_.empty()) {
      std::error_code ec;
      std::filesystem::remove_all(dir_, ec);
    }
  }
  NatsServer(const NatsServer&) = delete;
  NatsServer& operator=(const NatsServer&) = delete;

  bool ok() const { return ok_; }
  const std::string& why() const { return why_; }
  std::string url() const { return "nats://127.0.0.1:" + std::to_string(port_); }
  int port() const { return port_; }
  int mqtt_port() const { return mqtt_port_; }
  const std::string& dir() const { return dir_; }

  // kill -9 (a crash).
  void Kill() {
    if (pid_ > 0) {
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
      pid_ = -1;
    }
  }

 private:
  void Start() {
    const std::string log = dir_ + "/nats.log";
    pid_ = fork();
    if (pid_ == 0) {
      execl(binary_.c_str(), binary_.c_str(), "-c", (dir_ + "/nats.conf").c_str(), "-l",
            log.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    // Ready once its log says so (no sleep-and-hope): up to 30 s on a loaded machine.
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < deadline) {
      std::ifstream in(log);
      std::stringstream text;
      text << in.rdbuf();
      const std::string s = text.str();
      if (s.find("Server is ready") != std::string::npos) {
        port_ = PortAfter(s, "Listening for client connections on ");
        mqtt_port_ = PortAfter(s, "Listening for MQTT clients on ");
        ok_ = port_ > 0;
        if (!ok_) why_ = "nats-server started but its log names no client port: " + s;
        return;
      }
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        why_ = "nats-server exited at start: " + s;
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    why_ = "nats-server did not get ready within 30 s";
  }
  static int PortAfter(const std::string& log, const std::string& what) {
    const std::size_t at = log.find(what);
    if (at == std::string::npos) return 0;
    const std::size_t eol = log.find('\n', at);
    const std::string line = log.substr(at, eol - at);
    return std::atoi(line.c_str() + line.rfind(':') + 1);
  }

  std::string binary_;
  std::string dir_;
  std::string why_;
  pid_t pid_ = -1;
  int port_ = 0;
  int mqtt_port_ = 0;
  bool ok_ = false;
};

}  // namespace rtls::bus::testing
