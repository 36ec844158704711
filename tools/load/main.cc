// rtls-load: drives a running rtls-server over loopback with simulated `ranges` reports (N tags at
// R Hz, 8 anchors an epoch, over HTTP NDJSON or /ws/ingest), and measures what it does with them:
// accepted reports/s, 503s and errors, fixes stored/s, report-to-live latency, server CPU and
// memory, database size per million fixes, and whether every accepted report came out as a fix.
//
// How "no report lost" is counted (each report is one `ranges` epoch of one tag with a unique t):
//   accepted = the sum of "accepted" over the 202 replies (HTTP) and accepted replies (WebSocket);
//   after sending stops the tool waits until the stored and live counts reach `accepted`, or the
//   server's queues (rtls_engine_queue_depth, rtls_db_queue_rows) are empty and nothing moved for
//   2 s (10 flush intervals), or --drain-timeout (default 30 s) passes; then
//   - not solved  = accepted - delta(rtls_fixes_total)             (the engine made no fix)
//   - not stored  = accepted - delta(rtls_db_fixes_written_total)  (no committed row)
//   - not on live = accepted - fixes of our tags seen on /ws/live, matched by (tag, t)
//   - not in API  = for --verify-tags tags: accepted of that tag - points of its /track in the run
//   A run loses nothing when all four are 0. When the drain timed out with work still queued in the
//   server the verdict says BEHIND (late, not known lost: run-load.sh counts the db rows after the
//   server's clean stop, the final word). Exit status: 0 all well; 1 something lost or an error
//   (transport failure, an answer other than 202/503, a rejected report, a failed query, the live
//   feed closed); 2 bad options or no server; 3 nothing lost and no error, but 503s (overload);
//   4 the run did not finish in time; 6 (--soak) memory grew or latency drifted.
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cinttypes>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <fstream>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "core/site.h"
#include "server/httplib_include.h"
#include "tools/cli_args.h"
#include "tools/load/histogram.h"
#include "tools/load/proc_stats.h"
#include "tools/load/ws_client.h"

#ifndef RTLS_CONFIG_DIR
#define RTLS_CONFIG_DIR "config"
#endif

namespace rtls::load {
namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

constexpr const char* kUsage =
    "usage: rtls-load [options]\n"
    "  --port N            the server's HTTP port (default 8080)\n"
    "  --ws-port N         its WebSocket port (default: from GET /api/v1/config)\n"
    "  --host H            loopback only: 127.0.0.1 (default), localhost or ::1\n"
    "  --site FILE         the server's site file (anchors; default config/load-warehouse.json)\n"
    "  --tags N            simulated tags (default 1000), ids <prefix>00000...\n"
    "  --rate HZ           reports per second of each tag (default 10)\n"
    "  --duration S        seconds of sending (default 10)\n"
    "  --transport http|ws HTTP NDJSON POSTs or /ws/ingest frames (default http)\n"
    "  --batch N           reports per request or frame at most (default 100)\n"
    "  --connections N     parallel keep-alive connections (default 4)\n"
    "  --linger-ms N       a partial batch goes out when its oldest report waited this (default "
    "10)\n"
    "  --anchors N         ranges per report, the nearest anchors (default 8)\n"
    "  --no-live           do not watch /ws/live (no latency, no live check)\n"
    "  --omlox-subscribers N  also N omlox clients on the HTTP port's /v2/ws/socket, each\n"
    "                      subscribed to location_updates: report->omlox latency and counts\n"
    "  --verify-tags N     tags whose /track is counted at the end (default 20; 0: none)\n"
    "  --query-every S     every S s: GET /positions, a /track of the last minute, /zones, "
    "/metrics\n"
    "  --interval S        a row of the per-interval table every S s (default 10)\n"
    "  --drain-timeout S   wait at most this for the server to catch up after sending (default "
    "30)\n"
    "  --kind K            agv|item|person|reference|unknown: the kind the server's site lists "
    "the\n"
    "                      tags as (default: not listed, so the server makes them unknown); items\n"
    "                      stand still (see --moving). The server must be started with the site\n"
    "                      --print-site writes (run-load.sh does it when it sees --kind)\n"
    "  --moving SHARE      share of the tags that drive their circle (default 1, 0 for --kind "
    "item)\n"
    "  --print-site        print the site with the tags listed as --kind and exit\n"
    "  --server-pid PID    the server's process (default: the one listening on --port)\n"
    "  --db FILE           the server's SQLite file (size of file + -wal per million fixes)\n"
    "  --token T           Bearer token (ingest and read)\n"
    "  --tag-prefix P      tag id prefix (default ld-)\n"
    "  --seed N            positions and noise (default 1)\n"
    "  --json FILE         also write the results as JSON\n"
    "  --soak              also judge the intervals from the first ending at >= 120 s (after the\n"
    "                      zones' 60 s live window filled) to the last: RssAnon growth <= 1 kB "
    "per\n"
    "                      tag, last p99 <= 2 x that first p99 + 20 ms (exit 6 when not)\n";

// ---- options ----

struct Options {
  std::string host = "127.0.0.1";
  int port = 8080;
  int ws_port = 0;  // 0: ask the server
  std::string site_path = std::string(RTLS_CONFIG_DIR) + "/load-warehouse.json";
  int tags = 1000;
  double rate = 10.0;
  double duration = 10.0;
  bool ws = false;
  int batch = 100;
  int connections = 4;
  double linger_s = 0.010;
  int anchors = 8;
  bool live = true;
  int omlox_subscribers = 0;
  int verify_tags = 20;
  double query_every = 0.0;
  double interval = 10.0;
  double drain_timeout = 30.0;
  int server_pid = 0;
  std::string db_path;
  std::string token;
  std::string tag_prefix = "ld-";
  std::uint64_t seed = 1;
  std::string json_path;
  bool soak = false;     // also judge memory flatness and latency stability over the intervals
  std::string kind;      // "": the tags are not listed in the site
  double moving = -1.0;  // share of tags moving; < 0: 1, or 0 for items
  bool print_site = false;
};

[[noreturn]] void UsageError(const std::string& message) {
  std::fprintf(stderr, "rtls-load: %s\n%s", message.c_str(), kUsage);
  std::exit(2);
}

double ParseNumber(const std::string& name, const std::string& text, double lo, double hi) {
  std::string error;
  const std::optional<double> v = rtls::tools::ParseNumberArg(name, text, lo, hi, &error);
  if (!v) UsageError(error);
  return *v;
}

int ParseInt(const std::string& name, const std::string& text, int lo, int hi) {
  std::string error;
  const std::optional<long long> v = rtls::tools::ParseIntArg(name, text, lo, hi, &error);
  if (!v) UsageError(error);
  return static_cast<int>(*v);
}

Options ParseOptions(int argc, char** argv) {
  Options o;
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
      std::exit(0);
    }
    if (arg == "--soak") {
      if (inline_value) UsageError("--soak takes no value");
      o.soak = true;
      continue;
    }
    if (arg == "--print-site") {
      if (inline_value) UsageError("--print-site takes no value");
      o.print_site = true;
      continue;
    }
    if (arg == "--no-live") {
      if (inline_value) UsageError("--no-live takes no value");
      o.live = false;
      continue;
    }
    static const char* const kValued[] = {
        "--port",          "--ws-port",    "--host",        "--site",        "--tags",
        "--rate",          "--duration",   "--transport",   "--batch",       "--connections",
        "--linger-ms",     "--anchors",    "--verify-tags", "--query-every", "--interval",
        "--drain-timeout", "--server-pid", "--db",          "--token",       "--tag-prefix",
        "--seed",          "--json",       "--kind",        "--moving",      "--omlox-subscribers"};
    bool known = false;
    for (const char* k : kValued) known = known || arg == k;
    if (!known) UsageError("unknown argument \"" + arg + "\"");
    std::string v;
    if (inline_value) {
      v = *inline_value;
    } else {
      if (i + 1 >= argc) UsageError(arg + ": missing its value");
      v = argv[++i];
    }
    if (arg == "--port")
      o.port = ParseInt(arg, v, 1, 65535);
    else if (arg == "--omlox-subscribers")
      o.omlox_subscribers = ParseInt(arg, v, 0, 10000);
    else if (arg == "--ws-port")
      o.ws_port = ParseInt(arg, v, 1, 65535);
    else if (arg == "--host")
      o.host = v;
    else if (arg == "--site")
      o.site_path = v;
    else if (arg == "--tags")
      o.tags = ParseInt(arg, v, 1, 1000000);
    else if (arg == "--rate")
      o.rate = ParseNumber(arg, v, 0.01, 1000);
    else if (arg == "--duration")
      o.duration = ParseNumber(arg, v, 0.5, 86400);
    else if (arg == "--transport") {
      if (v != "http" && v != "ws")
        UsageError("--transport: expected http or ws, got \"" + v + "\"");
      o.ws = v == "ws";
    } else if (arg == "--batch")
      o.batch = ParseInt(arg, v, 1, 10000);
    else if (arg == "--connections")
      o.connections = ParseInt(arg, v, 1, 256);
    else if (arg == "--linger-ms")
      o.linger_s = ParseNumber(arg, v, 0, 10000) / 1000.0;
    else if (arg == "--anchors")
      o.anchors = ParseInt(arg, v, 3, 32);
    else if (arg == "--verify-tags")
      o.verify_tags = ParseInt(arg, v, 0, 1000000);
    else if (arg == "--query-every")
      o.query_every = ParseNumber(arg, v, 0.1, 3600);
    else if (arg == "--interval")
      o.interval = ParseNumber(arg, v, 0.5, 86400);
    else if (arg == "--drain-timeout")
      o.drain_timeout = ParseNumber(arg, v, 0, 3600);
    else if (arg == "--server-pid")
      o.server_pid = ParseInt(arg, v, 1, 1 << 30);
    else if (arg == "--db")
      o.db_path = v;
    else if (arg == "--token")
      o.token = v;
    else if (arg == "--tag-prefix") {
      if (v.empty() || v.size() > 40 || !core::IsValidId(v)) {
        UsageError("--tag-prefix: expected 1-40 characters of [A-Za-z0-9._:-], got \"" + v + "\"");
      }
      o.tag_prefix = v;
    } else if (arg == "--seed")
      o.seed = static_cast<std::uint64_t>(ParseInt(arg, v, 0, 1 << 30));
    else if (arg == "--json")
      o.json_path = v;
    else if (arg == "--kind") {
      if (!core::TagKindFromName(v)) {
        UsageError("--kind: expected agv, item, person, reference or unknown, got \"" + v + "\"");
      }
      o.kind = v;
    } else if (arg == "--moving")
      o.moving = ParseNumber(arg, v, 0, 1);
  }
  if (o.moving < 0.0) o.moving = o.kind == "item" ? 0.0 : 1.0;
  // The load goes to this machine only: a load tool pointed elsewhere by mistake is a flood.
  if (o.host != "127.0.0.1" && o.host != "localhost" && o.host != "::1" &&
      o.host.rfind("127.", 0) != 0) {
    UsageError("--host: only loopback addresses (127.0.0.0/8, localhost, ::1), got \"" + o.host +
               "\"");
  }
  if (o.verify_tags > o.tags) o.verify_tags = o.tags;
  if (o.connections > o.tags) UsageError("--connections: more connections than tags");
  return o;
}

// ---- report text ----

// Tag j's id: the prefix and j zero-padded to at least 5 digits ("ld-00042").
std::string TagId(const Options& o, int j) {
  const int width = std::max(5, static_cast<int>(std::to_string(o.tags - 1).size()));
  std::string id = std::to_string(j);
  id.insert(0, static_cast<std::size_t>(std::max(0, width - static_cast<int>(id.size()))), '0');
  return o.tag_prefix + id;
}

// Appends v / 10^decimals with exactly `decimals` digits after the point (v >= 0).
void AppendFixed(std::int64_t v, int decimals, std::string* out) {
  char buf[32];
  int n = 0;
  if (v < 0) v = 0;
  for (int i = 0; i < decimals; ++i) {
    buf[n++] = static_cast<char>('0' + v % 10);
    v /= 10;
  }
  if (decimals > 0) buf[n++] = '.';
  do {
    buf[n++] = static_cast<char>('0' + v % 10);
    v /= 10;
  } while (v > 0);
  while (n > 0) out->push_back(buf[--n]);
}

struct Rng {
  std::uint64_t s;
  explicit Rng(std::uint64_t seed) : s(seed * 0x9E3779B97F4A7C15ull + 0x1234567ull) {}
  std::uint64_t Next() {  // xorshift64*
    s ^= s >> 12;
    s ^= s << 25;
    s ^= s >> 27;
    return s * 0x2545F4914F6CDD1Dull;
  }
  double Uniform() { return static_cast<double>(Next() >> 11) * (1.0 / 9007199254740992.0); }
  // Unit-variance noise, nearly Gaussian: the sum of four uniforms (Irwin-Hall), rescaled.
  double Normal() {
    return (Uniform() + Uniform() + Uniform() + Uniform() - 2.0) * 1.7320508075688772;
  }
};

// Each tag drives a circle of radius 1.5 m at 0.45 m/s around its home (under the tracker's 3 m/s),
// ranging to the `anchors` anchors nearest its home.
struct TagModel {
  std::string prefix_text;  // {"type":"ranges","tag":"ld-00042","t":
  double home_x = 0, home_y = 0, phase = 0;
  bool moving = true;  // drives its circle; else stands at home (items)
  std::vector<int> anchors;
};

class ReportMaker {
 public:
  ReportMaker(const core::Site& site, const Options& o)
      : site_(site), range_sigma_(site.radio.range_sigma) {
    Rng rng(o.seed);
    for (const core::Anchor& a : site.anchors) {
      anchor_text_.push_back("{\"anchor\":\"" + a.id + "\",\"d\":");
    }
    const double margin = 2.0;
    const double w = site.bounds_max.x() - site.bounds_min.x() - 2 * margin;
    const double h = site.bounds_max.y() - site.bounds_min.y() - 2 * margin;
    tags_.resize(static_cast<std::size_t>(o.tags));
    for (int j = 0; j < o.tags; ++j) {
      TagModel& m = tags_[static_cast<std::size_t>(j)];
      m.prefix_text = "{\"type\":\"ranges\",\"tag\":\"" + TagId(o, j) + "\",\"t\":";
      // The first `moving` share of every 1000 tags move: a stable split whatever --tags is.
      m.moving = (j % 1000) < static_cast<int>(std::lround(o.moving * 1000.0));
      m.home_x = site.bounds_min.x() + margin + rng.Uniform() * std::max(0.0, w);
      m.home_y = site.bounds_min.y() + margin + rng.Uniform() * std::max(0.0, h);
      m.phase = rng.Uniform() * 6.283185307179586;
      std::vector<std::pair<double, int>> by_distance;
      for (std::size_t a = 0; a < site.anchors.size(); ++a) {
        const double dx = site.anchors[a].pos.x() - m.home_x;
        const double dy = site.anchors[a].pos.y() - m.home_y;
        by_distance.push_back({dx * dx + dy * dy, static_cast<int>(a)});
      }
      std::sort(by_distance.begin(), by_distance.end());
      for (int k = 0; k < o.anchors; ++k)
        m.anchors.push_back(by_distance[static_cast<std::size_t>(k)].second);
    }
  }

  // One NDJSON line: tag j at measurement time t_us (us since the UNIX epoch), `tau` s into the
  // run.
  void Append(int j, std::int64_t t_us, double tau, Rng* rng, std::string* out) const {
    const TagModel& m = tags_[static_cast<std::size_t>(j)];
    const double angle = m.phase + (m.moving ? 0.3 * tau : 0.0);
    const double x = m.home_x + 1.5 * std::cos(angle);
    const double y = m.home_y + 1.5 * std::sin(angle);
    out->append(m.prefix_text);
    AppendFixed(t_us, 6, out);
    out->append(",\"ranges\":[");
    for (std::size_t i = 0; i < m.anchors.size(); ++i) {
      const core::Anchor& a = site_.anchors[static_cast<std::size_t>(m.anchors[i])];
      const double dx = x - a.pos.x(), dy = y - a.pos.y(), dz = site_.tag_height - a.pos.z();
      const double d =
          std::sqrt(dx * dx + dy * dy + dz * dz) + a.bias + range_sigma_ * rng->Normal();
      if (i > 0) out->push_back(',');
      out->append(anchor_text_[static_cast<std::size_t>(m.anchors[i])]);
      AppendFixed(std::llround(std::max(0.0, d) * 1000.0), 3, out);
      out->push_back('}');
    }
    out->append("]}\n");
  }

 private:
  const core::Site& site_;
  double range_sigma_;
  std::vector<std::string> anchor_text_;
  std::vector<TagModel> tags_;
};

// ---- shared state ----

constexpr int kRing = 256;  // send times kept per tag: 25.6 s of epochs at 10 Hz

struct SendSlot {
  std::atomic<std::int64_t> k{-1};
  std::atomic<std::int64_t> sent_ns{0};
};

struct Counters {
  std::atomic<std::int64_t> requests{0};
  std::atomic<std::int64_t> generated{0};  // reports made (each sent at least once)
  std::atomic<std::int64_t> accepted{0};   // reports the server accepted
  std::atomic<std::int64_t> rejected{0};  // reports listed in "rejected" (an error: ours are valid)
  std::atomic<std::int64_t> overload_bodies{0};  // 503 answers (retried)
  std::atomic<std::int64_t> overload_reports{0};
  std::atomic<std::int64_t> given_up{0};        // reports still refused with 503 at the end
  std::atomic<std::int64_t> error_bodies{0};    // transport failures and answers other than 202/503
  std::atomic<std::int64_t> error_reports{0};   // reports in those bodies (fate unknown)
  std::atomic<std::int64_t> live_fixes{0};      // fixes of our tags seen on /ws/live
  std::atomic<std::int64_t> live_unmatched{0};  // ... whose send time was no longer kept
  std::atomic<std::int64_t> live_repeated{0};   // ... not newer than the tag's previous one
  std::atomic<std::int64_t> query_errors{0};
  std::atomic<bool> live_closed{false};
  std::atomic<std::int64_t> omlox_locations{0};  // our tags' Locations the omlox clients got
  std::atomic<std::int64_t> omlox_closed{0};     // omlox clients whose socket failed
};

struct Shared {
  Options o;
  core::Site site;
  int ws_port = 0;
  Clock::time_point t0;
  std::int64_t t0_wall_us = 0;
  std::unique_ptr<ReportMaker> maker;
  std::unique_ptr<SendSlot[]> slots;
  std::vector<std::uint32_t> tag_accepted;  // per tag; each tag belongs to one sender thread
  std::vector<std::uint32_t> tag_live;      // per tag; written by the live thread only
  std::vector<std::int64_t> tag_live_last_k;
  Counters c;
  LatencyHistogram latency;
  LatencyHistogram omlox_latency;  // recorded by every omlox client (atomic counts)
  std::mutex error_mu;
  std::vector<std::string> error_samples;  // the first few error messages
  std::atomic<bool> stop_live{false};

  void NoteError(const std::string& what) {
    std::lock_guard<std::mutex> lock(error_mu);
    if (error_samples.size() < 8) error_samples.push_back(what);
  }
  double Since() const { return std::chrono::duration<double>(Clock::now() - t0).count(); }
  std::int64_t NowNs() const {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - t0).count();
  }
};

// ---- HTTP helpers ----

std::unique_ptr<httplib::Client> MakeClient(const Shared& s, int read_timeout_s = 10) {
  auto cli = std::make_unique<httplib::Client>(s.o.host, s.o.port);
  cli->set_keep_alive(true);
  cli->set_connection_timeout(5, 0);
  cli->set_read_timeout(read_timeout_s, 0);
  cli->set_write_timeout(10, 0);
  cli->set_tcp_nodelay(true);
  if (!s.o.token.empty()) cli->set_bearer_token_auth(s.o.token.c_str());
  return cli;
}

using MetricMap = std::map<std::string, double>;

std::optional<MetricMap> FetchMetrics(httplib::Client* cli) {
  auto res = cli->Get("/metrics");
  if (!res || res->status != 200) return std::nullopt;
  MetricMap m;
  std::istringstream in(res->body);
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    const std::size_t sp = line.rfind(' ');
    if (sp == std::string::npos) continue;
    m[line.substr(0, sp)] = std::strtod(line.c_str() + sp + 1, nullptr);
  }
  return m;
}

double Metric(const MetricMap& m, const char* name) {
  const auto it = m.find(name);
  return it == m.end() ? 0.0 : it->second;
}

// ---- senders ----

enum class Outcome { kAccepted, kOverloaded, kError };

struct Answer {
  Outcome outcome = Outcome::kError;
  std::string body;
  std::string what;  // for errors
};

class Transport {
 public:
  virtual ~Transport() = default;
  virtual Answer Send(const std::string& body) = 0;
};

class HttpTransport : public Transport {
 public:
  explicit HttpTransport(const Shared& s) : cli_(MakeClient(s)) {}
  Answer Send(const std::string& body) override {
    Answer a;
    auto res = cli_->Post("/api/v1/reports", body, "application/x-ndjson");
    if (!res) {
      a.what = "POST /api/v1/reports: " + httplib::to_string(res.error());
      return a;
    }
    a.body = res->body;
    if (res->status == 202) {
      a.outcome = Outcome::kAccepted;
    } else if (res->status == 503) {
      a.outcome = Outcome::kOverloaded;
    } else {
      a.what =
          "POST /api/v1/reports: " + std::to_string(res->status) + " " + res->body.substr(0, 200);
    }
    return a;
  }

 private:
  std::unique_ptr<httplib::Client> cli_;
};

class WsTransport : public Transport {
 public:
  WsTransport(const Shared& s) : s_(s) {}
  Answer Send(const std::string& body) override {
    Answer a;
    std::string error;
    if (!connected_) {
      ws_ = std::make_unique<BlockingWs>();
      if (!ws_->Connect(s_.o.host, s_.ws_port, "/ws/ingest", s_.o.token, &error)) {
        a.what = "/ws/ingest: " + error;
        return a;
      }
      connected_ = true;
    }
    if (!ws_->Write(body, &error)) {
      connected_ = false;
      a.what = "/ws/ingest write: " + error;
      return a;
    }
    std::optional<std::string> reply = ws_->Read(std::chrono::milliseconds(10000), &error);
    if (!reply) {
      connected_ = false;
      a.what = "/ws/ingest reply: " + error;
      return a;
    }
    a.body = std::move(*reply);
    if (a.body.find("\"accepted\":") != std::string::npos) {
      a.outcome = Outcome::kAccepted;
    } else if (a.body.find("\"overloaded\"") != std::string::npos) {
      a.outcome = Outcome::kOverloaded;
    } else {
      a.what = "/ws/ingest: " + a.body.substr(0, 200);
    }
    return a;
  }

 private:
  const Shared& s_;
  bool connected_ = false;
  std::unique_ptr<BlockingWs> ws_;
};

struct Pending {
  int tag;
  std::int64_t k;
};

// Handles a 202's body: counts accepted reports per tag; any rejected one is an error.
void CountAccepted(Shared& s, const std::string& body, const std::vector<Pending>& pending) {
  std::vector<bool> rejected(pending.size(), false);
  std::int64_t n_rejected = 0;
  if (body.find("\"rejected\":[]") == std::string::npos) {
    const json reply = json::parse(body, nullptr, false);
    if (reply.is_object() && reply.contains("rejected") && reply["rejected"].is_array()) {
      for (const json& r : reply["rejected"]) {
        const std::size_t i = r.value("index", static_cast<std::size_t>(0));
        if (i < rejected.size() && !rejected[i]) {
          rejected[i] = true;
          ++n_rejected;
        }
        if (n_rejected == 1) s.NoteError("rejected report: " + r.dump().substr(0, 200));
      }
    }
  }
  std::int64_t accepted = 0;
  for (std::size_t i = 0; i < pending.size(); ++i) {
    if (rejected[i]) continue;
    ++s.tag_accepted[static_cast<std::size_t>(pending[i].tag)];
    ++accepted;
  }
  // The server's own count must agree with ours.
  const std::size_t at = body.find("\"accepted\":");
  if (at != std::string::npos) {
    const long long said = std::atoll(body.c_str() + at + 11);
    if (said != accepted) {
      s.NoteError("reply says accepted " + std::to_string(said) + ", expected " +
                  std::to_string(accepted));
      s.c.error_bodies.fetch_add(1, std::memory_order_relaxed);
    }
  }
  s.c.accepted.fetch_add(accepted, std::memory_order_relaxed);
  s.c.rejected.fetch_add(n_rejected, std::memory_order_relaxed);
}

// Sends the batch; a 503 is retried (the whole body, as the server asks) until 5 s after the end.
void SendBatch(Shared& s, Transport* t, const std::string& body,
               const std::vector<Pending>& pending) {
  for (int attempt = 0;; ++attempt) {
    const std::int64_t now_ns = s.NowNs();
    for (const Pending& p : pending) {
      SendSlot& slot =
          s.slots[static_cast<std::size_t>(p.tag) * kRing + static_cast<std::size_t>(p.k % kRing)];
      slot.sent_ns.store(now_ns, std::memory_order_relaxed);
      slot.k.store(p.k, std::memory_order_release);
    }
    s.c.requests.fetch_add(1, std::memory_order_relaxed);
    const Answer a = t->Send(body);
    const auto n = static_cast<std::int64_t>(pending.size());
    if (a.outcome == Outcome::kAccepted) {
      CountAccepted(s, a.body, pending);
      return;
    }
    if (a.outcome == Outcome::kError) {
      // Fate unknown (the server may have taken it): not retried, so that no epoch comes twice.
      s.c.error_bodies.fetch_add(1, std::memory_order_relaxed);
      s.c.error_reports.fetch_add(n, std::memory_order_relaxed);
      s.NoteError(a.what);
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      return;
    }
    s.c.overload_bodies.fetch_add(1, std::memory_order_relaxed);
    s.c.overload_reports.fetch_add(n, std::memory_order_relaxed);
    if (s.Since() > s.o.duration + 5.0) {
      s.c.given_up.fetch_add(n, std::memory_order_relaxed);
      return;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(std::min(20 * (attempt + 1), 200)));
  }
}

// Connection `c` sends the epochs of tags c, c + C, ...: epoch k of tag j is due at
// (k + j / N) / R s into the run, so the N tags' reports are spread evenly over each period.
void SenderLoop(Shared& s, int c) {
  const Options& o = s.o;
  std::unique_ptr<Transport> transport;
  if (o.ws) {
    transport = std::make_unique<WsTransport>(s);
  } else {
    transport = std::make_unique<HttpTransport>(s);
  }
  std::vector<int> mine;
  for (int j = c; j < o.tags; j += o.connections) mine.push_back(j);
  Rng rng(o.seed * 1000003u + static_cast<std::uint64_t>(c) + 1);
  std::string body;
  body.reserve(static_cast<std::size_t>(o.batch) * (90 + 28 * static_cast<std::size_t>(o.anchors)));
  std::vector<Pending> pending;
  pending.reserve(static_cast<std::size_t>(o.batch));
  std::int64_t k = 0;
  std::size_t idx = 0;
  const double period = 1.0 / o.rate;
  auto due = [&](std::int64_t kk, std::size_t i) {
    return (static_cast<double>(kk) + static_cast<double>(mine[i]) / o.tags) * period;
  };
  double first_due = 0.0;
  for (;;) {
    const double now = s.Since();
    if (now > o.duration + 2.0) break;  // too far behind: the rest stays unsent (counted)
    bool done = false;
    while (static_cast<int>(pending.size()) < o.batch) {
      const double at = due(k, idx);
      if (at >= o.duration) {
        done = true;
        break;
      }
      if (at > now) break;
      if (pending.empty()) first_due = at;
      const int j = mine[idx];
      s.maker->Append(j, s.t0_wall_us + static_cast<std::int64_t>(std::llround(at * 1e6)), at, &rng,
                      &body);
      pending.push_back({j, k});
      if (++idx == mine.size()) {
        idx = 0;
        ++k;
      }
    }
    const bool full = static_cast<int>(pending.size()) >= o.batch;
    if (!pending.empty() && (full || done || now - first_due >= o.linger_s)) {
      s.c.generated.fetch_add(static_cast<std::int64_t>(pending.size()), std::memory_order_relaxed);
      SendBatch(s, transport.get(), body, pending);
      body.clear();
      pending.clear();
      continue;
    }
    if (done) break;
    std::this_thread::sleep_for(std::chrono::microseconds(1000));
  }
}

// The reports the schedule holds for the run: epochs k of tag j with (k + j/N) / R < duration.
std::int64_t Scheduled(const Options& o) {
  std::int64_t total = 0;
  for (int j = 0; j < o.tags; ++j) {
    const double x = o.duration * o.rate - static_cast<double>(j) / o.tags;
    total += static_cast<std::int64_t>(std::ceil(x - 1e-9));
  }
  return total;
}

// ---- live feed ----

// The epoch k of tag j's report at time t: t = t0 + (k + j/N) / R  =>  k = (t - t0) R - j/N,
// rounded (a time to the millisecond is enough: R <= 100 Hz).
std::int64_t EpochOf(const Shared& s, std::size_t tag, double t) {
  const double period_us = 1e6 / s.o.rate;
  const double t_us = t * 1e6 - static_cast<double>(s.t0_wall_us);
  return std::llround(t_us / period_us - static_cast<double>(tag) / s.o.tags);
}

// Records the send->receive latency of tag's epoch k in `h`; false when the send slot was reused
// already: epoch slot_k > k was sent before this fix came, and epochs go out one period apart, so
// the latency was at least that much, recorded as that lower bound (the caller counts it).
bool RecordLatency(Shared& s, std::size_t tag, std::int64_t k, std::int64_t recv_ns,
                   LatencyHistogram* h) {
  const SendSlot& slot =
      s.slots[tag * kRing + static_cast<std::size_t>(((k % kRing) + kRing) % kRing)];
  const std::int64_t slot_k = slot.k.load(std::memory_order_acquire);
  const double latency =
      static_cast<double>(recv_ns - slot.sent_ns.load(std::memory_order_relaxed)) * 1e-9;
  if (slot_k != k) {
    if (slot_k > k) h->Record(latency + static_cast<double>(slot_k - k) / s.o.rate);
    return false;
  }
  h->Record(latency);
  return true;
}

// The next `key` (`"field":"<prefix>`) in [*p, end) followed by the number of one of our tags and
// its closing quote: true with *tag and *p at that quote; false when no more are left.
bool NextOwnTag(const char** p, const char* end, const std::string& key, long tags,
                std::size_t* tag) {
  for (;;) {
    const void* hit = memmem(*p, static_cast<std::size_t>(end - *p), key.data(), key.size());
    if (hit == nullptr) return false;
    const char* q = static_cast<const char*>(hit) + key.size();
    long j = 0;
    int digits = 0;
    while (q < end && *q >= '0' && *q <= '9') {
      j = j * 10 + (*q++ - '0');
      ++digits;
    }
    *p = q;
    if (digits == 0 || q >= end || *q != '"' || j >= tags) continue;
    *tag = static_cast<std::size_t>(j);
    return true;
  }
}

// Scans a {"type":"fixes","fixes":[...]} message for our tags' (tag, t) without a JSON parser: each
// Fix opens with {"tag":"...","t":... (core's AppendFixJson).
void HandleLive(Shared& s, const std::string& text, std::int64_t recv_ns) {
  static constexpr char kFixes[] = "{\"type\":\"fixes\"";
  if (text.compare(0, sizeof kFixes - 1, kFixes) != 0) return;
  const std::string key = "\"tag\":\"" + s.o.tag_prefix;
  const char* p = text.c_str();
  const char* end = p + text.size();
  std::size_t tag = 0;
  while (NextOwnTag(&p, end, key, s.o.tags, &tag)) {
    static constexpr char kT[] = "\",\"t\":";
    if (static_cast<std::size_t>(end - p) < sizeof kT || std::strncmp(p, kT, sizeof kT - 1) != 0)
      continue;
    p += sizeof kT - 1;
    char* after = nullptr;
    const double t = std::strtod(p, &after);
    p = after;
    const std::int64_t k = EpochOf(s, tag, t);
    s.c.live_fixes.fetch_add(1, std::memory_order_relaxed);
    ++s.tag_live[tag];
    if (k <= s.tag_live_last_k[tag]) s.c.live_repeated.fetch_add(1, std::memory_order_relaxed);
    s.tag_live_last_k[tag] = std::max(s.tag_live_last_k[tag], k);
    if (!RecordLatency(s, tag, k, recv_ns, &s.latency)) {
      s.c.live_unmatched.fetch_add(1, std::memory_order_relaxed);
    }
  }
}

// An omlox location_updates message: each Location of our tags ({"position":..., "provider_id":
// "<prefix>N", "trackables": [...], "timestamp_generated": "2026-...Z", ...}, omlox_wire.cc's
// order) gives a report->omlox latency.
void HandleOmlox(Shared& s, const std::string& text, std::int64_t recv_ns) {
  const std::string key = "\"provider_id\":\"" + s.o.tag_prefix;
  static constexpr char kTime[] = "\"timestamp_generated\":\"";
  const char* p = text.c_str();
  const char* end = p + text.size();
  std::size_t tag = 0;
  while (NextOwnTag(&p, end, key, s.o.tags, &tag)) {
    const void* at = memmem(p, static_cast<std::size_t>(end - p), kTime, sizeof kTime - 1);
    if (at == nullptr) break;
    p = static_cast<const char*>(at) + sizeof kTime - 1;
    // "YYYY-MM-DDTHH:MM:SS.mmmZ" (always UTC with milliseconds, omlox_wire.cc's Rfc3339).
    std::tm tm{};
    int ms = 0;
    if (end - p < 24 || std::sscanf(p, "%4d-%2d-%2dT%2d:%2d:%2d.%3dZ", &tm.tm_year, &tm.tm_mon,
                                    &tm.tm_mday, &tm.tm_hour, &tm.tm_min, &tm.tm_sec, &ms) != 7) {
      continue;
    }
    tm.tm_year -= 1900;
    tm.tm_mon -= 1;
    const double t = static_cast<double>(timegm(&tm)) + ms * 1e-3;
    s.c.omlox_locations.fetch_add(1, std::memory_order_relaxed);
    RecordLatency(s, tag, EpochOf(s, tag, t), recv_ns, &s.omlox_latency);
  }
}

void OmloxLoop(Shared& s, BlockingWs* ws) {
  while (!s.stop_live.load()) {
    std::string error;
    std::optional<std::string> text = ws->Read(std::chrono::milliseconds(60000), &error);
    if (!text) {
      if (!s.stop_live.load()) {
        s.c.omlox_closed.fetch_add(1);
        s.NoteError("/v2/ws/socket: " + error);
      }
      return;
    }
    HandleOmlox(s, *text, s.NowNs());
  }
}

void LiveLoop(Shared& s, BlockingWs* ws) {
  while (!s.stop_live.load()) {
    std::string error;
    // Pings come every 30 s, so a minute without a message means the feed is dead.
    std::optional<std::string> text = ws->Read(std::chrono::milliseconds(60000), &error);
    if (!text) {
      if (!s.stop_live.load()) {
        s.c.live_closed.store(true);
        s.NoteError("/ws/live: " + error);
      }
      return;
    }
    HandleLive(s, *text, s.NowNs());
  }
}

// ---- server resources ----

struct ResourceLog {
  std::mutex mu;
  std::vector<std::pair<double, ProcSample>> samples;  // (s into the run, sample)
};

// ---- periodic queries ----

struct QueryStat {
  std::int64_t n = 0, errors = 0;
  double sum_ms = 0, max_ms = 0;
  std::int64_t bytes = 0;
};

void QueryLoop(Shared& s, std::map<std::string, QueryStat>* stats, std::mutex* mu,
               std::atomic<bool>* stop) {
  auto cli = MakeClient(s, 30);
  char track[160];
  std::snprintf(track, sizeof track, "%s%0*d", s.o.tag_prefix.c_str(),
                std::max(5, static_cast<int>(std::to_string(s.o.tags - 1).size())), 0);
  const std::string tag0 = track;
  double next = s.o.query_every;
  while (!stop->load()) {
    if (s.Since() < next) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      continue;
    }
    next += s.o.query_every;
    const double now_wall = static_cast<double>(s.t0_wall_us) * 1e-6 + s.Since();
    char path[256];
    std::snprintf(path, sizeof path, "/api/v1/tags/%s/track?from=%.3f&to=%.3f&limit=1000",
                  tag0.c_str(), now_wall - 60.0, now_wall + 1.0);
    const std::pair<const char*, std::string> queries[] = {{"positions", "/api/v1/positions"},
                                                           {"track", path},
                                                           {"zones", "/api/v1/zones"},
                                                           {"metrics", "/metrics"}};
    for (const auto& [name, target] : queries) {
      const auto t0 = Clock::now();
      auto res = cli->Get(target);
      const double ms = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
      std::lock_guard<std::mutex> lock(*mu);
      QueryStat& q = (*stats)[name];
      ++q.n;
      q.sum_ms += ms;
      q.max_ms = std::max(q.max_ms, ms);
      if (!res || res->status != 200) {
        ++q.errors;
        s.c.query_errors.fetch_add(1, std::memory_order_relaxed);
        s.NoteError(std::string("GET ") + target + ": " +
                    (res ? std::to_string(res->status) + " " + res->body.substr(0, 200)
                         : httplib::to_string(res.error())));
      } else {
        q.bytes += static_cast<std::int64_t>(res->body.size());
      }
    }
  }
}

// ---- output ----

std::string Fmt(const char* format, double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, format, v);
  return buf;
}

struct IntervalRow {
  double t_end = 0, seconds = 0;
  double sent_per_s = 0, accepted_per_s = 0, stored_per_s = 0, live_per_s = 0;
  std::int64_t overload = 0, errors = 0;
  double p50_ms = 0, p99_ms = 0, max_ms = 0;
  double rss_mb = 0, anon_mb = 0, cpu_cores = 0;
  double sqlite_mb = 0;  // SQLite's heap (rtls_db_sqlite_memory_bytes): bounded page caches
  double engine_queue = 0, db_queue = 0;
};

// Verifies, through the REST API, that every accepted epoch of tag j is stored: its track over the
// run.
std::int64_t CountStoredPoints(const Shared& s, httplib::Client* cli, int j, std::string* error) {
  char id[64];
  std::snprintf(id, sizeof id, "%s%0*d", s.o.tag_prefix.c_str(),
                std::max(5, static_cast<int>(std::to_string(s.o.tags - 1).size())), j);
  const double from = static_cast<double>(s.t0_wall_us) * 1e-6 - 0.001;
  const double to = from + s.o.duration + 1.0;
  std::int64_t n = 0;
  double cursor = from;
  for (int page = 0; page < 10000; ++page) {
    char path[256];
    std::snprintf(path, sizeof path, "/api/v1/tags/%s/track?from=%.6f&to=%.6f&limit=1000", id,
                  cursor, to);
    auto res = cli->Get(path);
    if (!res || res->status != 200) {
      *error = std::string("GET ") + path + ": " +
               (res ? std::to_string(res->status) : httplib::to_string(res.error()));
      return -1;
    }
    const json j_res = json::parse(res->body, nullptr, false);
    if (!j_res.is_object() || !j_res.contains("points")) {
      *error = std::string("GET ") + path + ": not a track";
      return -1;
    }
    n += static_cast<std::int64_t>(j_res["points"].size());
    if (!j_res.contains("next") || j_res["next"].is_null()) break;
    cursor = j_res["next"].get<double>();
  }
  return n;
}

int Run(const Options& o) {
  Shared s;
  s.o = o;
  {
    std::ifstream in(o.site_path);
    if (!in) UsageError("--site: cannot read " + o.site_path);
    std::stringstream ss;
    ss << in.rdbuf();
    const core::Status st = core::ParseSite(ss.str(), &s.site);
    if (!st.ok()) UsageError("--site: " + o.site_path + ": " + st.message());
    if (static_cast<int>(s.site.anchors.size()) < o.anchors) {
      UsageError("--anchors: " + std::to_string(o.anchors) + " but the site has " +
                 std::to_string(s.site.anchors.size()) + " anchors");
    }
  }
  if (o.print_site) {
    // The site with our tags listed as --kind, for the server (run-load.sh starts it with this).
    core::Site site = s.site;
    const core::TagKind kind = core::TagKindFromName(o.kind.empty() ? "unknown" : o.kind).value();
    for (int j = 0; j < o.tags; ++j) {
      core::TagInfo info;
      info.id = TagId(o, j);
      info.kind = kind;
      if (kind == core::TagKind::kReference) info.pos = core::Vec3(0, 0, site.tag_height);
      site.tags.push_back(std::move(info));
    }
    std::fputs(core::SiteToJson(site, 1).c_str(), stdout);
    std::fputs("\n", stdout);
    return 0;
  }
  auto control = MakeClient(s, 30);
  // The server must be there and must know our site's anchors.
  auto cfg = control->Get("/api/v1/config");
  if (!cfg || cfg->status != 200) {
    std::fprintf(
        stderr, "rtls-load: no rtls-server answers GET /api/v1/config on %s:%d (%s)\n",
        o.host.c_str(), o.port,
        cfg ? std::to_string(cfg->status).c_str() : httplib::to_string(cfg.error()).c_str());
    return 2;
  }
  const json config = json::parse(cfg->body, nullptr, false);
  s.ws_port = o.ws_port != 0 ? o.ws_port : (config.is_object() ? config.value("ws_port", 0) : 0);
  if ((o.ws || o.live) && s.ws_port == 0) {
    std::fprintf(stderr, "rtls-load: GET /api/v1/config names no ws_port; give --ws-port\n");
    return 2;
  }
  if (auto site = control->Get("/api/v1/site"); site && site->status == 200) {
    const json j_site = json::parse(site->body, nullptr, false);
    std::size_t known = 0;
    if (j_site.is_object() && j_site.contains("anchors")) {
      for (const core::Anchor& a : s.site.anchors) {
        for (const json& sa : j_site["anchors"]) known += sa.value("id", "") == a.id ? 1 : 0;
      }
    }
    if (known != s.site.anchors.size()) {
      std::fprintf(stderr,
                   "rtls-load: the server's site does not have the anchors of %s (start it with "
                   "--site %s)\n",
                   o.site_path.c_str(), o.site_path.c_str());
      return 2;
    }
  }
  const int pid = o.server_pid != 0 ? o.server_pid : FindListeningPid(o.port);
  if (pid == 0)
    std::fprintf(stderr,
                 "rtls-load: no process found listening on port %d: no CPU/memory figures\n",
                 o.port);

  s.maker = std::make_unique<ReportMaker>(s.site, o);
  s.slots = std::make_unique<SendSlot[]>(static_cast<std::size_t>(o.tags) * kRing);
  s.tag_accepted.assign(static_cast<std::size_t>(o.tags), 0);
  s.tag_live.assign(static_cast<std::size_t>(o.tags), 0);
  s.tag_live_last_k.assign(static_cast<std::size_t>(o.tags), -1);

  // Watchdog: the whole run is bounded whatever the server does.
  const double budget = o.duration + o.drain_timeout + 120.0;
  std::thread([budget] {
    std::this_thread::sleep_for(std::chrono::duration<double>(budget));
    std::fprintf(stderr, "rtls-load: the run did not finish within %.0f s (server stuck?)\n",
                 budget);
    std::_Exit(4);
  }).detach();

  const std::optional<MetricMap> m_before = FetchMetrics(control.get());
  if (!m_before) {
    std::fprintf(stderr, "rtls-load: GET /metrics failed\n");
    return 2;
  }
  const ProcSample proc_start = pid ? SampleProcess(pid) : ProcSample{};

  BlockingWs live_ws;
  std::thread live_thread;
  if (o.live) {
    std::string error;
    if (!live_ws.Connect(o.host, s.ws_port, "/ws/live", o.token, &error)) {
      std::fprintf(stderr, "rtls-load: /ws/live: %s\n", error.c_str());
      return 2;
    }
  }

  // omlox clients, on the HTTP port (the REST base's host:port, as omlox clients build it).
  std::vector<std::unique_ptr<BlockingWs>> omlox_ws;
  std::vector<std::thread> omlox_threads;
  for (int i = 0; i < o.omlox_subscribers; ++i) {
    auto ws = std::make_unique<BlockingWs>();
    std::string error;
    const std::string target =
        "/v2/ws/socket" + (o.token.empty() ? std::string() : "?token=" + o.token);
    if (!ws->Connect(o.host, o.port, target, "", &error) ||
        !ws->Write(R"({"event":"subscribe","topic":"location_updates"})", &error)) {
      std::fprintf(stderr, "rtls-load: omlox client %d: %s\n", i, error.c_str());
      return 2;
    }
    const std::optional<std::string> ack = ws->Read(std::chrono::milliseconds(5000), &error);
    if (!ack || ack->find("\"subscribed\"") == std::string::npos) {
      std::fprintf(stderr, "rtls-load: omlox client %d: no subscribed answer (%s)\n", i,
                   ack ? ack->c_str() : error.c_str());
      return 2;
    }
    omlox_ws.push_back(std::move(ws));
  }

  s.t0 = Clock::now();
  s.t0_wall_us = std::chrono::duration_cast<std::chrono::microseconds>(
                     std::chrono::system_clock::now().time_since_epoch())
                     .count();
  if (o.live) live_thread = std::thread([&] { LiveLoop(s, &live_ws); });
  for (auto& ws : omlox_ws) omlox_threads.emplace_back([&s, w = ws.get()] { OmloxLoop(s, w); });
  rusage self_start{};
  getrusage(RUSAGE_SELF, &self_start);
  const std::vector<ThreadCpu> threads_start = pid ? SampleThreads(pid) : std::vector<ThreadCpu>{};

  // Monitor: /proc every second, a table row every --interval.
  ResourceLog resources;
  std::vector<IntervalRow> rows;
  std::atomic<bool> stop_monitor{false};
  std::thread monitor([&] {
    auto cli = MakeClient(s, 30);
    double next_row = o.interval;
    double last_row_t = 0.0;
    LatencyHistogram::Snapshot lat_before = s.latency.Take();
    MetricMap m_last = *m_before;
    std::int64_t sent_last = 0, acc_last = 0, ovl_last = 0, err_last = 0, live_last = 0;
    double cpu_last = proc_start.cpu_s;
    for (int tick = 1; !stop_monitor.load(); ++tick) {
      while (s.Since() < tick && !stop_monitor.load())
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      if (stop_monitor.load()) break;
      const double now = s.Since();
      ProcSample p = pid ? SampleProcess(pid) : ProcSample{};
      {
        std::lock_guard<std::mutex> lock(resources.mu);
        resources.samples.push_back({now, p});
      }
      if (now + 1e-6 < next_row || now > o.duration + 0.5) continue;
      next_row += o.interval;
      IntervalRow r;
      r.t_end = now;
      r.seconds = now - last_row_t;
      const std::optional<MetricMap> m_now = FetchMetrics(cli.get());
      const LatencyHistogram::Snapshot lat_now = s.latency.Take();
      const std::int64_t sent = s.c.generated.load(), acc = s.c.accepted.load(),
                         ovl = s.c.overload_bodies.load(),
                         err = s.c.error_bodies.load() + s.c.rejected.load() +
                               s.c.query_errors.load(),
                         live = s.c.live_fixes.load();
      r.sent_per_s = static_cast<double>(sent - sent_last) / r.seconds;
      r.accepted_per_s = static_cast<double>(acc - acc_last) / r.seconds;
      r.live_per_s = static_cast<double>(live - live_last) / r.seconds;
      r.overload = ovl - ovl_last;
      r.errors = err - err_last;
      if (m_now) {
        r.stored_per_s = (Metric(*m_now, "rtls_db_fixes_written_total") -
                          Metric(m_last, "rtls_db_fixes_written_total")) /
                         r.seconds;
        r.engine_queue = Metric(*m_now, "rtls_engine_queue_depth");
        r.db_queue = Metric(*m_now, "rtls_db_queue_rows");
        r.sqlite_mb = Metric(*m_now, "rtls_db_sqlite_memory_bytes") / 1048576.0;
        m_last = *m_now;
      }
      r.p50_ms = lat_now.Quantile(0.5, &lat_before) * 1e3;
      r.p99_ms = lat_now.Quantile(0.99, &lat_before) * 1e3;
      r.max_ms = lat_now.IntervalMax(&lat_before) * 1e3;
      r.rss_mb = static_cast<double>(p.rss_bytes) / 1048576.0;
      r.anon_mb = static_cast<double>(p.anon_bytes) / 1048576.0;
      r.cpu_cores = p.ok ? (p.cpu_s - cpu_last) / r.seconds : 0.0;
      cpu_last = p.cpu_s;
      std::fprintf(stderr,
                   "rtls-load: %6.1f s  sent %8.0f/s  accepted %8.0f/s  stored %8.0f/s  live "
                   "%8.0f/s  503 %5" PRId64 "  errors %3" PRId64
                   "  p50 %7.1f ms  p99 %7.1f ms  rss %7.1f MB  cpu %4.2f\n",
                   r.t_end, r.sent_per_s, r.accepted_per_s, r.stored_per_s, r.live_per_s,
                   r.overload, r.errors, r.p50_ms, r.p99_ms, r.rss_mb, r.cpu_cores);
      rows.push_back(r);
      lat_before = lat_now;
      sent_last = sent;
      acc_last = acc;
      ovl_last = ovl;
      err_last = err;
      live_last = live;
      last_row_t = now;
    }
  });

  std::map<std::string, QueryStat> query_stats;
  std::mutex query_mu;
  std::atomic<bool> stop_queries{false};
  std::thread queries;
  if (o.query_every > 0)
    queries = std::thread([&] { QueryLoop(s, &query_stats, &query_mu, &stop_queries); });

  std::vector<std::thread> senders;
  for (int c = 0; c < o.connections; ++c) senders.emplace_back([&s, c] { SenderLoop(s, c); });
  for (std::thread& t : senders) t.join();
  const double send_end = s.Since();
  const ProcSample proc_end = pid ? SampleProcess(pid) : ProcSample{};
  const std::vector<ThreadCpu> threads_end = pid ? SampleThreads(pid) : std::vector<ThreadCpu>{};
  rusage self_end{};
  getrusage(RUSAGE_SELF, &self_end);
  stop_queries.store(true);
  if (queries.joinable()) queries.join();
  const std::optional<MetricMap> m_send_end = FetchMetrics(control.get());

  // Drain: until the stored and live counts reach what was accepted, or nothing moved for 2 s
  // (10 flush intervals of the default 200 ms), or --drain-timeout.
  const std::int64_t accepted = s.c.accepted.load();
  const double fixes0 = Metric(*m_before, "rtls_fixes_total");
  const double stored0 = Metric(*m_before, "rtls_db_fixes_written_total");
  std::optional<MetricMap> m_after = m_send_end;
  const char* drain_end = "complete";
  {
    const auto drain_start = Clock::now();
    auto last_change = Clock::now();
    double last_stored = -1, last_live = -1;
    for (;;) {
      m_after = FetchMetrics(control.get());
      const double stored =
          m_after ? Metric(*m_after, "rtls_db_fixes_written_total") - stored0 : last_stored;
      const double fixes = m_after ? Metric(*m_after, "rtls_fixes_total") - fixes0 : 0;
      const auto live = static_cast<double>(s.c.live_fixes.load());
      const bool complete =
          stored >= static_cast<double>(accepted) && fixes >= static_cast<double>(accepted) &&
          (!o.live || s.c.live_closed.load() || live >= static_cast<double>(accepted));
      if (complete) {
        // One more batch interval, so that a duplicate on the live feed would show.
        std::this_thread::sleep_for(std::chrono::milliseconds(250));
        break;
      }
      if (stored != last_stored || live != last_live) {
        last_change = Clock::now();
        last_stored = stored;
        last_live = live;
      }
      // The server still holds work while either queue is not empty: then only the timeout ends
      // the wait. With both empty, 2 s without progress means nothing more will come.
      const bool queued = m_after && (Metric(*m_after, "rtls_engine_queue_depth") > 0 ||
                                      Metric(*m_after, "rtls_db_queue_rows") > 0);
      if (queued) last_change = Clock::now();
      const auto now = Clock::now();
      if (now - drain_start > std::chrono::duration<double>(o.drain_timeout)) {
        drain_end = "timeout";
        break;
      }
      if (now - last_change > std::chrono::seconds(2)) {
        drain_end = "idle";
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  }
  const double drain_seconds = s.Since() - send_end;
  m_after = FetchMetrics(control.get());
  stop_monitor.store(true);
  monitor.join();
  s.stop_live.store(true);
  if (o.live) {
    live_ws.CloseFromAnyThread();
    live_thread.join();
  }
  for (auto& ws : omlox_ws) ws->CloseFromAnyThread();
  for (std::thread& t : omlox_threads) t.join();
  const ProcSample proc_final = pid ? SampleProcess(pid) : ProcSample{};

  // Verify through the API for a spread of tags.
  std::int64_t api_missing = 0, api_extra = 0, api_checked = 0, api_points = 0;
  for (int i = 0; i < o.verify_tags; ++i) {
    const int j = static_cast<int>(static_cast<std::int64_t>(i) * o.tags / o.verify_tags);
    std::string error;
    const std::int64_t n = CountStoredPoints(s, control.get(), j, &error);
    if (n < 0) {
      s.c.query_errors.fetch_add(1);
      s.NoteError(error);
      continue;
    }
    ++api_checked;
    api_points += n;
    const auto want = static_cast<std::int64_t>(s.tag_accepted[static_cast<std::size_t>(j)]);
    if (n < want) api_missing += want - n;
    if (n > want) api_extra += n - want;
  }

  // ---- figures ----
  const MetricMap& ma = m_after ? *m_after : *m_before;
  const MetricMap& me = m_send_end ? *m_send_end : ma;
  const std::int64_t scheduled = Scheduled(o);
  const std::int64_t generated = s.c.generated.load();
  const auto fixes_delta = static_cast<std::int64_t>(Metric(ma, "rtls_fixes_total") - fixes0);
  const auto stored_delta =
      static_cast<std::int64_t>(Metric(ma, "rtls_db_fixes_written_total") - stored0);
  const auto server_accepted = static_cast<std::int64_t>(
      Metric(ma, "rtls_reports_accepted_total") - Metric(*m_before, "rtls_reports_accepted_total"));
  const std::int64_t not_solved = std::max<std::int64_t>(0, accepted - fixes_delta);
  const std::int64_t not_stored = std::max<std::int64_t>(0, accepted - stored_delta);
  std::int64_t live_missing = 0;
  if (o.live) {
    for (int j = 0; j < o.tags; ++j) {
      const auto a = static_cast<std::int64_t>(s.tag_accepted[static_cast<std::size_t>(j)]);
      const auto l = static_cast<std::int64_t>(s.tag_live[static_cast<std::size_t>(j)]);
      if (l < a) live_missing += a - l;
    }
  }
  const std::int64_t errors = s.c.error_bodies.load() + s.c.rejected.load() +
                              s.c.query_errors.load() + (s.c.live_closed.load() ? 1 : 0) +
                              s.c.omlox_closed.load() + s.c.live_repeated.load() + api_extra;
  const bool lost = not_solved > 0 || not_stored > 0 || live_missing > 0 || api_missing > 0;
  // Still queued in the server when the drain timed out: late (the contract's flush interval is
  // missed), not known lost; run-load.sh counts the db after the server's clean stop.
  const bool behind = lost && std::string(drain_end) == "timeout";
  const LatencyHistogram::Snapshot lat = s.latency.Take();

  double cpu_cores = 0;
  if (proc_start.ok && proc_end.ok) cpu_cores = (proc_end.cpu_s - proc_start.cpu_s) / send_end;
  // Memory: RSS at the end against RSS after a warm-up (a fifth of the run, at most 10 s): the
  // growth per tag says whether memory stays flat.
  double rss_warm = 0, rss_max = 0, rss_end = 0, anon_warm = 0, anon_end = 0;
  {
    std::lock_guard<std::mutex> lock(resources.mu);
    const double warm_t = std::min(10.0, o.duration / 5.0);
    for (const auto& [t, p] : resources.samples) {
      if (!p.ok) continue;
      if (rss_warm == 0 && t >= warm_t) {
        rss_warm = static_cast<double>(p.rss_bytes);
        anon_warm = static_cast<double>(p.anon_bytes);
      }
      if (t <= send_end) {
        rss_max = std::max(rss_max, static_cast<double>(p.rss_bytes));
        rss_end = static_cast<double>(p.rss_bytes);
      }
    }
  }
  if (proc_end.ok) {
    rss_end = static_cast<double>(proc_end.rss_bytes);
    anon_end = static_cast<double>(proc_end.anon_bytes);
  }
  if (rss_warm == 0) {
    rss_warm = static_cast<double>(proc_start.rss_bytes);
    anon_warm = static_cast<double>(proc_start.anon_bytes);
  }
  const double growth_per_tag = (rss_end - rss_warm) / o.tags;
  const double anon_growth_per_tag = (anon_end - anon_warm) / o.tags;
  const std::int64_t db_bytes =
      o.db_path.empty() ? 0 : FileSize(o.db_path) + FileSize(o.db_path + "-wal");
  const double db_rows_total = Metric(ma, "rtls_db_fixes_written_total");
  const double db_per_million =
      db_rows_total > 0 ? static_cast<double>(db_bytes) / (db_rows_total / 1e6) : 0;
  const double client_cpu =
      (static_cast<double>(self_end.ru_utime.tv_sec + self_end.ru_stime.tv_sec -
                           self_start.ru_utime.tv_sec - self_start.ru_stime.tv_sec) +
       1e-6 * static_cast<double>(self_end.ru_utime.tv_usec + self_end.ru_stime.tv_usec -
                                  self_start.ru_utime.tv_usec - self_start.ru_stime.tv_usec)) /
      send_end;

  // Server threads by CPU over the sending window.
  std::vector<ThreadCpu> thread_use;
  for (const ThreadCpu& e : threads_end) {
    double before = 0;
    for (const ThreadCpu& b : threads_start) {
      if (b.tid == e.tid) before = b.cpu_s;
    }
    thread_use.push_back({e.tid, e.name, (e.cpu_s - before) / send_end});
  }
  // Unnamed threads (comm = the program's name) are labelled by creation order, #0 the main thread
  // (rtls-server starts the db threads, then the engine worker, the WebSocket io, then HTTP).
  std::sort(thread_use.begin(), thread_use.end(),
            [](const ThreadCpu& a, const ThreadCpu& b) { return a.tid < b.tid; });
  const std::string program = thread_use.empty() ? "" : thread_use[0].name;
  for (std::size_t i = 0; i < thread_use.size(); ++i) {
    if (thread_use[i].name == program) thread_use[i].name = "#" + std::to_string(i);
  }
  std::sort(thread_use.begin(), thread_use.end(),
            [](const ThreadCpu& a, const ThreadCpu& b) { return a.cpu_s > b.cpu_s; });

  // ---- table ----
  const double offered = static_cast<double>(scheduled) / o.duration;
  std::printf("\nrtls-load: %d tags x %g Hz over %s (batch %d, %d connections), %g s, live %s\n",
              o.tags, o.rate, o.ws ? "WebSocket /ws/ingest" : "HTTP NDJSON", o.batch, o.connections,
              o.duration, o.live ? "on" : "off");
  auto row = [](const char* name, const std::string& value) {
    std::printf("  %-34s %s\n", name, value.c_str());
  };
  auto I = [](std::int64_t v) { return std::to_string(v); };
  row("offered reports/s (schedule)", Fmt("%.0f", offered));
  row("sent reports/s", Fmt("%.0f", static_cast<double>(generated) / o.duration));
  row("accepted reports/s", Fmt("%.0f", static_cast<double>(accepted) / o.duration));
  row("fixes stored/s (during sending)",
      Fmt("%.0f", (Metric(me, "rtls_db_fixes_written_total") - stored0) / send_end));
  row("requests (bodies/frames)", I(s.c.requests.load()));
  row("503 answers (reports, retried)",
      I(s.c.overload_bodies.load()) + " (" + I(s.c.overload_reports.load()) + ")");
  row("unsent (behind schedule)", I(scheduled - generated));
  row("given up after 503s", I(s.c.given_up.load()));
  row("errors", I(errors) + "  (transport/status " + I(s.c.error_bodies.load()) + ", rejected " +
                    I(s.c.rejected.load()) + ", queries " + I(s.c.query_errors.load()) + ")");
  row("accepted reports", I(accepted) + " (server counted " + I(server_accepted) + ")");
  row("lost: not solved", I(not_solved) + " (fixes made " + I(fixes_delta) + ")");
  row("lost: not stored", I(not_stored) + " (stored " + I(stored_delta) + ", drain " +
                              Fmt("%.1f s", drain_seconds) + " " + drain_end + ")");
  row("lost: not on /ws/live", o.live ? I(live_missing) + " (seen " + I(s.c.live_fixes.load()) +
                                            ", repeated " + I(s.c.live_repeated.load()) + ")"
                                      : "-");
  row("lost: not in /track",
      I(api_missing) + " of " + I(api_points) + " points, " + I(api_checked) + " tags");
  if (o.live) {
    row("report->live latency p50/p90/p99", Fmt("%.1f", lat.Quantile(0.5) * 1e3) + " / " +
                                                Fmt("%.1f", lat.Quantile(0.9) * 1e3) + " / " +
                                                Fmt("%.1f ms", lat.Quantile(0.99) * 1e3));
    row("report->live latency max", Fmt("%.1f ms", lat.max * 1e3) + " (" +
                                        I(static_cast<std::int64_t>(lat.total)) + " samples, " +
                                        I(s.c.live_unmatched.load()) +
                                        " older than the send-time ring: lower bounds)");
  }
  if (o.omlox_subscribers > 0) {
    const LatencyHistogram::Snapshot ol = s.omlox_latency.Take();
    row("omlox location_updates",
        I(o.omlox_subscribers) + " subscribers, " + I(s.c.omlox_locations.load()) +
            " Locations of ours received (" + I(accepted * o.omlox_subscribers) + " = accepted x " +
            I(o.omlox_subscribers) + "), " + I(s.c.omlox_closed.load()) + " sockets failed");
    row("report->omlox latency p50/p90/p99", Fmt("%.1f", ol.Quantile(0.5) * 1e3) + " / " +
                                                 Fmt("%.1f", ol.Quantile(0.9) * 1e3) + " / " +
                                                 Fmt("%.1f ms", ol.Quantile(0.99) * 1e3));
    row("report->omlox latency max",
        Fmt("%.1f ms", ol.max * 1e3) + " (" + I(static_cast<std::int64_t>(ol.total)) + " samples)");
  }
  if (pid) {
    row("server pid", I(pid));
    row("server CPU (cores, while sending)", Fmt("%.2f", cpu_cores));
    row("server RSS start / warm / end",
        Fmt("%.1f", static_cast<double>(proc_start.rss_bytes) / 1048576.0) + " / " +
            Fmt("%.1f", rss_warm / 1048576.0) + " / " + Fmt("%.1f MB", rss_end / 1048576.0));
    row("server peak RSS (VmHWM)",
        Fmt("%.1f MB", static_cast<double>(proc_final.hwm_bytes) / 1048576.0));
    row("  of which RssAnon (heap)",
        Fmt("%.1f", static_cast<double>(proc_start.anon_bytes) / 1048576.0) + " / " +
            Fmt("%.1f", anon_warm / 1048576.0) + " / " + Fmt("%.1f MB", anon_end / 1048576.0));
    row("RSS growth after warm-up per tag", Fmt("%.0f bytes", growth_per_tag) + " (RssAnon " +
                                                Fmt("%.0f bytes", anon_growth_per_tag) + ")");
  }
  row("load tool CPU (cores)", Fmt("%.2f", client_cpu));
  if (!o.db_path.empty()) {
    row("db file + wal",
        Fmt("%.1f", static_cast<double>(FileSize(o.db_path)) / 1048576.0) + " + " +
            Fmt("%.1f", static_cast<double>(FileSize(o.db_path + "-wal")) / 1048576.0) + " = " +
            Fmt("%.1f MB", static_cast<double>(db_bytes) / 1048576.0) + " for " +
            I(static_cast<std::int64_t>(db_rows_total)) + " fixes");
    row("db size per million fixes", Fmt("%.1f MB", db_per_million / 1048576.0));
  }
  if (!thread_use.empty()) {
    std::string top;
    for (std::size_t i = 0; i < thread_use.size() && i < 6; ++i) {
      if (i) top += ", ";
      top += thread_use[i].name + " " + Fmt("%.2f", thread_use[i].cpu_s);
    }
    row("busiest server threads (cores)", top);
    row("",
        "(#n: the n-th thread started, #0 main; which is which: gdb -p PID -batch -ex 'thread "
        "apply all bt')");
  }
  if (!rows.empty()) {
    std::printf("\n  %7s %9s %9s %9s %9s %6s %6s %8s %8s %8s %8s %8s %9s %5s %8s\n", "t (s)",
                "sent/s", "accept/s", "stored/s", "live/s", "503", "errors", "p50 ms", "p99 ms",
                "max ms", "RSS MB", "anon MB", "sqlite MB", "CPU", "queue");
    for (const IntervalRow& r : rows) {
      std::printf("  %7.1f %9.0f %9.0f %9.0f %9.0f %6" PRId64 " %6" PRId64
                  " %8.1f %8.1f %8.1f %8.1f %8.1f %9.1f %5.2f %8.0f\n",
                  r.t_end, r.sent_per_s, r.accepted_per_s, r.stored_per_s, r.live_per_s, r.overload,
                  r.errors, r.p50_ms, r.p99_ms, r.max_ms, r.rss_mb, r.anon_mb, r.sqlite_mb,
                  r.cpu_cores, r.engine_queue);
    }
  }
  if (!query_stats.empty()) {
    std::printf("\n  %-10s %6s %7s %9s %9s %10s\n", "query", "n", "errors", "mean ms", "max ms",
                "bytes/query");
    for (const auto& [name, q] : query_stats) {
      std::printf("  %-10s %6" PRId64 " %7" PRId64 " %9.1f %9.1f %10.0f\n", name.c_str(), q.n,
                  q.errors, q.n ? q.sum_ms / static_cast<double>(q.n) : 0.0, q.max_ms,
                  q.n ? static_cast<double>(q.bytes) / static_cast<double>(q.n) : 0.0);
    }
  }
  for (const std::string& e : s.error_samples) std::printf("  error: %s\n", e.c_str());
  int exit_code = (lost || errors > 0) ? 1 : (s.c.overload_bodies.load() > 0 ? 3 : 0);
  json soak = nullptr;
  if (o.soak) {
    if (rows.size() < 2) {
      std::printf("  soak: fewer than two intervals, no memory/latency verdict\n");
    } else {
      // The zones' live statistics keep the last live_window_s (60 s) of fixes, so memory rises
      // for the first minute by design: the base is the first interval ending at 120 s or later.
      std::size_t base = 0;
      while (base + 2 < rows.size() && rows[base].t_end < 120.0) ++base;
      const IntervalRow& first = rows[base];
      const IntervalRow& last = rows.back();
      const double growth = (last.rss_mb - first.rss_mb) * 1048576.0 / o.tags;
      const double anon_growth = (last.anon_mb - first.anon_mb) * 1048576.0 / o.tags;
      // SQLite's part of the heap (page caches, bounded by cache_kib a connection): shown, to tell
      // caches filling from a leak; the verdict is on the whole heap.
      const double sqlite_growth = (last.sqlite_mb - first.sqlite_mb) * 1048576.0 / o.tags;
      double p99_min = first.p99_ms, p99_max = first.p99_ms;
      for (std::size_t i = base; i < rows.size(); ++i) {
        const IntervalRow& r = rows[i];
        p99_min = std::min(p99_min, r.p99_ms);
        p99_max = std::max(p99_max, r.p99_ms);
      }
      // The heap (RssAnon) must stay flat; RSS also counts the db's pages that SQLite maps
      // (mmap_size), which the kernel can drop, so it is shown but not judged.
      const bool flat = anon_growth <= 1024.0;
      const bool stable = !o.live || last.p99_ms <= 2.0 * first.p99_ms + 20.0;
      std::printf(
          "  soak: memory %s (RssAnon %.1f MB at %.0f s -> %.1f MB at %.0f s, %.0f bytes/tag, of "
          "which SQLite "
          "%.1f -> %.1f MB, %.0f bytes/tag; RSS %.1f -> %.1f MB, %.0f bytes/tag)\n",
          flat ? "flat" : "GROWS", first.anon_mb, first.t_end, last.anon_mb, last.t_end,
          anon_growth, first.sqlite_mb, last.sqlite_mb, sqlite_growth, first.rss_mb, last.rss_mb,
          growth);
      std::printf("  soak: latency %s (p99 first %.1f ms, last %.1f ms, range %.1f..%.1f ms)\n",
                  stable ? "stable" : "UNSTABLE", first.p99_ms, last.p99_ms, p99_min, p99_max);
      soak = {{"memory_flat", flat},
              {"rss_growth_per_tag_bytes", growth},
              {"anon_growth_per_tag_bytes", anon_growth},
              {"sqlite_growth_per_tag_bytes", sqlite_growth},
              {"latency_stable", stable},
              {"p99_first_ms", first.p99_ms},
              {"p99_last_ms", last.p99_ms},
              {"p99_min_ms", p99_min},
              {"p99_max_ms", p99_max}};
      if ((!flat || !stable) && exit_code != 1) exit_code = 6;
    }
  }
  std::printf("  verdict: %s\n",
              exit_code == 0   ? "ok: nothing lost, no errors, no 503"
              : exit_code == 3 ? "nothing lost, no errors, but the server answered 503 (overload)"
              : exit_code == 6 ? "nothing lost, no errors, but memory grows or latency drifts"
              : behind ? "BEHIND: accepted reports not stored/solved within the drain timeout "
                         "(the server's queues still held work)"
              : lost   ? "REPORTS LOST"
                       : "ERRORS");
  std::fflush(stdout);

  if (!o.json_path.empty()) {
    json out = {{"tags", o.tags},
                {"rate_hz", o.rate},
                {"duration_s", o.duration},
                {"transport", o.ws ? "ws" : "http"},
                {"batch", o.batch},
                {"connections", o.connections},
                {"live", o.live},
                {"seed", o.seed},
                {"offered_per_s", offered},
                {"sent_per_s", static_cast<double>(generated) / o.duration},
                {"accepted_per_s", static_cast<double>(accepted) / o.duration},
                {"stored_per_s", (Metric(me, "rtls_db_fixes_written_total") - stored0) / send_end},
                {"requests", s.c.requests.load()},
                {"overload_503", s.c.overload_bodies.load()},
                {"overload_reports", s.c.overload_reports.load()},
                {"unsent", scheduled - generated},
                {"given_up", s.c.given_up.load()},
                {"errors", errors},
                {"error_bodies", s.c.error_bodies.load()},
                {"rejected", s.c.rejected.load()},
                {"query_errors", s.c.query_errors.load()},
                {"accepted", accepted},
                {"server_accepted", server_accepted},
                {"fixes", fixes_delta},
                {"stored", stored_delta},
                {"drain_s", drain_seconds},
                {"drain_end", drain_end},
                {"behind", behind},
                {"lost",
                 {{"not_solved", not_solved},
                  {"not_stored", not_stored},
                  {"not_live", live_missing},
                  {"not_in_api", api_missing},
                  {"api_tags", api_checked}}},
                {"omlox",
                 {{"subscribers", o.omlox_subscribers},
                  {"locations", s.c.omlox_locations.load()},
                  {"sockets_failed", s.c.omlox_closed.load()},
                  {"p50_ms", s.omlox_latency.Take().Quantile(0.5) * 1e3},
                  {"p99_ms", s.omlox_latency.Take().Quantile(0.99) * 1e3},
                  {"max_ms", s.omlox_latency.Take().max * 1e3}}},
                {"latency_ms",
                 {{"p50", lat.Quantile(0.5) * 1e3},
                  {"p90", lat.Quantile(0.9) * 1e3},
                  {"p99", lat.Quantile(0.99) * 1e3},
                  {"max", lat.max * 1e3},
                  {"samples", lat.total}}},
                {"server",
                 {{"pid", pid},
                  {"cpu_cores", cpu_cores},
                  {"rss_start_bytes", proc_start.rss_bytes},
                  {"rss_warm_bytes", rss_warm},
                  {"rss_end_bytes", rss_end},
                  {"hwm_bytes", proc_final.hwm_bytes},
                  {"rss_growth_per_tag_bytes", growth_per_tag},
                  {"anon_warm_bytes", anon_warm},
                  {"anon_end_bytes", anon_end},
                  {"anon_growth_per_tag_bytes", anon_growth_per_tag}}},
                {"client_cpu_cores", client_cpu},
                {"db",
                 {{"bytes", db_bytes},
                  {"fixes", db_rows_total},
                  {"bytes_per_million_fixes", db_per_million}}},
                {"exit_code", exit_code}};
    json threads = json::array();
    for (std::size_t i = 0; i < thread_use.size() && i < 12; ++i) {
      threads.push_back({{"tid", thread_use[i].tid},
                         {"name", thread_use[i].name},
                         {"cores", thread_use[i].cpu_s}});
    }
    out["server"]["threads"] = threads;
    json j_rows = json::array();
    for (const IntervalRow& r : rows) {
      j_rows.push_back({{"t", r.t_end},
                        {"sent_per_s", r.sent_per_s},
                        {"accepted_per_s", r.accepted_per_s},
                        {"stored_per_s", r.stored_per_s},
                        {"live_per_s", r.live_per_s},
                        {"overload_503", r.overload},
                        {"errors", r.errors},
                        {"p50_ms", r.p50_ms},
                        {"p99_ms", r.p99_ms},
                        {"max_ms", r.max_ms},
                        {"rss_bytes", r.rss_mb * 1048576.0},
                        {"anon_bytes", r.anon_mb * 1048576.0},
                        {"sqlite_bytes", r.sqlite_mb * 1048576.0},
                        {"cpu_cores", r.cpu_cores},
                        {"engine_queue", r.engine_queue},
                        {"db_queue", r.db_queue}});
    }
    out["intervals"] = j_rows;
    json j_q = json::object();
    for (const auto& [name, q] : query_stats) {
      j_q[name] = {{"n", q.n},
                   {"errors", q.errors},
                   {"mean_ms", q.n ? q.sum_ms / static_cast<double>(q.n) : 0.0},
                   {"max_ms", q.max_ms}};
    }
    out["queries"] = j_q;
    out["error_samples"] = s.error_samples;
    out["soak"] = soak;
    std::ofstream f(o.json_path);
    f << out.dump(2) << "\n";
    if (!f) {
      std::fprintf(stderr, "rtls-load: --json: cannot write %s\n", o.json_path.c_str());
      return 2;
    }
  }
  return exit_code;
}

}  // namespace
}  // namespace rtls::load

int main(int argc, char** argv) {
  const rtls::load::Options options = rtls::load::ParseOptions(argc, argv);
  return rtls::load::Run(options);
}
