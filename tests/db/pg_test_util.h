// A PostgreSQL server of the test program's own, on loopback, started at first use and stopped
// at exit (tests/db/pg_local.sh: initdb in a temporary folder, run as `nobody` when the tests run
// as root, a free port, the unix socket in that folder). Tests skip with the reason when the
// binaries are absent:
//   PgServer& pg = PgServer::Shared();
//   if (!pg.ok()) GTEST_SKIP() << pg.why();
//   const std::string uri = pg.NewDatabase();   // a fresh, empty database for this test
#pragma once

#include <stdio.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <string>

namespace rtls::db::testing {

class PgServer {
 public:
  static PgServer& Shared() {
    static PgServer server;
    return server;
  }
  bool ok() const { return ok_; }
  const std::string& why() const { return why_; }
  // Creates a new database and returns its URI (empty, and why() says why, on failure).
  std::string NewDatabase() {
    static std::atomic<int> n{0};
    const std::string name = "rtls_test_" + std::to_string(getpid()) + "_" + std::to_string(++n);
    const std::string cmd =
        Bin() + "/createdb -h 127.0.0.1 -p " + port_ + " -U rtls " + name + " 2>&1";
    if (std::system(cmd.c_str()) != 0) {
      why_ = "createdb failed: " + cmd;
      return "";
    }
    return "postgresql://rtls@127.0.0.1:" + port_ + "/" + name;
  }
  // postgresql://rtls@127.0.0.1:PORT/postgres
  const std::string& uri() const { return uri_; }

  ~PgServer() {
    if (dir_.empty()) return;
    const std::string stop = Script() + " stop " + dir_ + " >/dev/null 2>&1";
    [[maybe_unused]] const int rc = std::system(stop.c_str());
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

 private:
  static std::string Bin() {
    const char* bin = std::getenv("PG_BIN");
    return bin != nullptr ? bin : "/usr/lib/postgresql/15/bin";
  }
  static std::string Script() { return std::string(RTLS_SOURCE_DIR) + "/tests/db/pg_local.sh"; }

  PgServer() {
    std::string pattern = (std::filesystem::temp_directory_path() / "rtls_pg_XXXXXX").string();
    if (mkdtemp(pattern.data()) == nullptr) {
      why_ = "mkdtemp failed";
      return;
    }
    dir_ = pattern;
    // Tests need no durability: fsync off keeps initdb and the writes fast.
    const std::string cmd = Script() + " start " + dir_ + " -c fsync=off 2>" + dir_ + ".err";
    FILE* p = popen(cmd.c_str(), "r");
    if (p == nullptr) {
      why_ = "cannot run " + cmd;
      return;
    }
    char buf[512];
    std::string out;
    while (fgets(buf, sizeof(buf), p) != nullptr) out += buf;
    const int status = pclose(p);
    const int rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
    std::string err;
    if (FILE* e = fopen((dir_ + ".err").c_str(), "r")) {
      while (fgets(buf, sizeof(buf), e) != nullptr) err += buf;
      fclose(e);
    }
    std::filesystem::remove(dir_ + ".err");
    if (rc == 77) {
      why_ = "PostgreSQL not installed: " + err;
      return;
    }
    if (rc != 0) {
      why_ = "PostgreSQL did not start (" + cmd + "): " + err;
      return;
    }
    while (!out.empty() && (out.back() == '\n' || out.back() == '\r')) out.pop_back();
    uri_ = out;
    port_ = uri_.substr(uri_.rfind(':') + 1);
    port_ = port_.substr(0, port_.find('/'));
    ok_ = true;
  }

  bool ok_ = false;
  std::string why_;
  std::string dir_;
  std::string uri_;
  std::string port_;
};

}  // namespace rtls::db::testing
