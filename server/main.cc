// rtls-server --site FILE [--db FILE | --store URI] [--port N] [--ws-port N] [--config FILE]
// [--simulate] (CONTRACT.md section 0). Exit status: 0 after a clean stop, 1 when the server cannot
// start, 2 for a bad command line.
#include <malloc.h>
#include <pthread.h>
#include <sys/resource.h>

#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <optional>
#include <string>
#include <vector>

#include "bus/bus.h"
#include "db/open_track_store.h"
#include "server/server.h"

namespace {

constexpr const char* kUsage =
    "usage: rtls-server --site FILE [--db FILE | --store URI] [--port N] [--ws-port N] "
    "[--config FILE] [--simulate] [--bus nats://host:port[,...]] [--role all|ingest|engine|api]\n"
    "  --site FILE     the site file (anchors, shelves, zones, tags; required)\n"
    "  --db FILE       the SQLite track store (default rtls.db): --store sqlite:FILE\n"
    "  --store URI     sqlite:FILE or postgresql://[user[:password]@]host[:port]/dbname\n"
    "  --port N        HTTP port (default 8080; 0 takes a free port)\n"
    "  --ws-port N     WebSocket port (default HTTP port + 1; 0 takes a free port)\n"
    "  --config FILE   server settings (see config/server.md)\n"
    "  --simulate      feed the server from the built-in simulator of the site's tags\n"
    "  --bus URIS      NATS JetStream servers (several nodes share reports and fixes)\n"
    "  --role ROLE     all (default), ingest, engine or api (needs --bus; docs/cluster.md)\n";

int UsageError(const std::string& message) {
  std::fprintf(stderr, "rtls-server: %s\n%s", message.c_str(), kUsage);
  return 2;
}

std::optional<int> ParsePort(const std::string& text) {
  if (text.empty() || text.size() > 5) return std::nullopt;
  int value = 0;
  for (char c : text) {
    if (c < '0' || c > '9') return std::nullopt;
    value = value * 10 + (c - '0');
  }
  if (value > 65535) return std::nullopt;
  return value;
}

}  // namespace

int main(int argc, char** argv) {
  rtls::server::ServerOptions options;
  bool have_site = false;
  bool have_db = false;
  bool have_port = false;
  bool have_config = false;
  bool have_role = false;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    std::optional<std::string> inline_value;
    const std::size_t eq = arg.find('=');
    if (arg.rfind("--", 0) == 0 && eq != std::string::npos) {
      inline_value = arg.substr(eq + 1);
      arg = arg.substr(0, eq);
    }
    if (arg == "-h" || arg == "--help") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (arg == "--simulate") {
      if (inline_value) return UsageError("--simulate takes no value");
      options.simulate = true;
      continue;
    }
    const bool takes_value = arg == "--site" || arg == "--db" || arg == "--store" ||
                             arg == "--port" || arg == "--ws-port" || arg == "--config" ||
                             arg == "--bus" || arg == "--role";
    if (!takes_value) return UsageError("unknown argument \"" + arg + "\"");
    std::string value;
    if (inline_value) {
      value = *inline_value;
    } else {
      if (i + 1 >= argc) return UsageError(arg + ": missing its value");
      value = argv[++i];
    }
    if (value.empty()) return UsageError(arg + ": empty value");
    if (arg == "--site") {
      if (have_site) return UsageError("--site given twice");
      options.site_path = value;
      have_site = true;
    } else if (arg == "--db" || arg == "--store") {
      if (have_db) return UsageError(arg + ": give one of --db and --store, once");
      std::string why;
      if (arg == "--store" && !rtls::db::ValidStoreUri(value, &why)) {
        return UsageError("--store: " + why);
      }
      // ServerOptions::db_path holds a store URI (sqlite:, postgresql://) or a file.
      options.db_path = arg == "--db" ? "sqlite:" + value : value;
      have_db = true;
    } else if (arg == "--bus") {
      if (!options.bus_uri.empty()) return UsageError("--bus given twice");
      std::vector<std::string> servers;
      std::string why;
      if (!rtls::bus::ParseBusUri(value, &servers, &why)) return UsageError("--bus: " + why);
      options.bus_uri = value;
    } else if (arg == "--role") {
      if (have_role) return UsageError("--role given twice");
      if (!rtls::server::ParseRole(value, &options.role)) {
        return UsageError("--role: expected all, ingest, engine or api, got \"" + value + "\"");
      }
      have_role = true;
    } else if (arg == "--config") {
      if (have_config) return UsageError("--config given twice");
      options.config_path = value;
      have_config = true;
    } else {
      const std::optional<int> port = ParsePort(value);
      if (!port)
        return UsageError(arg + ": expected a port number 0..65535, got \"" + value + "\"");
      if (arg == "--port") {
        if (have_port) return UsageError("--port given twice");
        options.http_port = *port;
        have_port = true;
      } else {
        if (options.ws_port) return UsageError("--ws-port given twice");
        options.ws_port = *port;
      }
    }
  }
  if (!have_site) return UsageError("--site FILE is required");
  if (have_role && options.role != rtls::server::Role::kAll && options.bus_uri.empty()) {
    return UsageError("--role " + std::string(rtls::server::RoleName(options.role)) +
                      ": needs --bus nats://...");
  }
  if (options.ws_port && *options.ws_port != 0 && *options.ws_port == options.http_port) {
    return UsageError("--ws-port: must differ from --port (WebSocket is served on its own port)");
  }
  if (!options.ws_port && options.http_port == 65535) {
    return UsageError(
        "--port 65535: the default WebSocket port (+1) does not exist; give --ws-port");
  }

  // glibc gives each of up to 8 x cores threads its own malloc arena, and an arena keeps what it
  // freed: with the HTTP pool's dozens of threads the heap kept growing for minutes in the soak
  // (RssAnon at 300 s 47.7 MB with the default, 27.4 MB with 2 arenas, 20 000 fixes/s). Small
  // allocations go through each thread's cache anyway. MALLOC_ARENA_MAX in the environment wins.
  if (std::getenv("MALLOC_ARENA_MAX") == nullptr) mallopt(M_ARENA_MAX, 2);

  // Connections cost a descriptor each (HTTP and WebSocket caps are in the hundreds): the soft
  // limit (often 1024) up to the hard one.
  rlimit nofile{};
  if (getrlimit(RLIMIT_NOFILE, &nofile) == 0 && nofile.rlim_cur < nofile.rlim_max) {
    nofile.rlim_cur = nofile.rlim_max;
    (void)setrlimit(RLIMIT_NOFILE, &nofile);
  }

  // Every thread the server starts inherits this mask, so SIGINT/SIGTERM reach sigwait below only.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  std::signal(SIGPIPE, SIG_IGN);

  rtls::server::Server server;
  const rtls::core::Status status = server.Start(options);
  if (!status.ok()) {
    std::fprintf(stderr, "rtls-server: %s\n", status.message().c_str());
    return 1;
  }
  int received = 0;
  sigwait(&signals, &received);
  std::fprintf(stderr, "rtls-server: %s received, stopping (flushing accepted reports)\n",
               received == SIGINT ? "SIGINT" : "SIGTERM");
  server.Stop();
  std::fprintf(stderr, "rtls-server: stopped cleanly\n");
  return 0;
}
