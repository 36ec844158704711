#include "server/server.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>
#include <utility>
#include <vector>

#include "db/error.h"
#include "db/open_track_store.h"
#include "db/track_writer.h"
#include "db/wall_clock.h"
#include "server/anchor_routes.h"
#include "server/auth.h"
#include "server/bus_node.h"
#include "server/http_server.h"
#include "server/ingest.h"
#include "server/omlox_hub.h"
#include "server/pipeline.h"
#include "server/ws_server.h"
#include "sim/simulator.h"

#ifndef RTLS_WEB_ROOT
#define RTLS_WEB_ROOT "web"
#endif

namespace rtls::server {
namespace {

bool IsDir(const std::string& path) {
  struct stat st {};
  return stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

core::Status ReadFile(const std::string& path, std::string* out) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return core::Status::Error(path + ": cannot open");
  std::stringstream text;
  text << in.rdbuf();
  *out = text.str();
  return core::Status::Ok();
}

// Replaces `path` with `text` so that a crash leaves the old file or the new one, whole: a temp
// file beside it, written and fsynced, renamed over it, the folder fsynced.
core::Status WriteFileAtomically(const std::string& path, std::string_view text) {
  const std::string tmp = path + ".tmp";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) return core::Status::Error(tmp + ": cannot create: " + std::strerror(errno));
  std::string body(text);
  if (body.empty() || body.back() != '\n') body += '\n';
  std::size_t done = 0;
  while (done < body.size()) {
    const ssize_t n = ::write(fd, body.data() + done, body.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    done += static_cast<std::size_t>(n);
  }
  const int write_errno = errno;
  const bool ok = done == body.size() && ::fsync(fd) == 0;
  ::close(fd);
  if (!ok) {
    ::unlink(tmp.c_str());
    return core::Status::Error(tmp + ": cannot write: " + std::strerror(write_errno));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int rename_errno = errno;
    ::unlink(tmp.c_str());
    return core::Status::Error(path + ": cannot replace: " + std::strerror(rename_errno));
  }
  const std::size_t slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : path.substr(0, slash + 1);
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
  return core::Status::Ok();
}

}  // namespace

std::string DefaultWebRoot() {
  char buf[4096];
  const ssize_t n = readlink("/proc/self/exe", buf, sizeof(buf) - 1);
  if (n > 0) {
    std::string exe(buf, static_cast<std::size_t>(n));
    const std::string dir = exe.substr(0, exe.find_last_of('/'));
    if (IsDir(dir + "/web")) return dir + "/web";
    if (IsDir(dir + "/../share/rtls/web")) return dir + "/../share/rtls/web";
  }
  return RTLS_WEB_ROOT;
}

struct Server::Impl {
  Settings settings;
  Metrics metrics;
  std::unique_ptr<db::TrackStore> store;
  std::unique_ptr<db::TrackWriter> writer;
  std::unique_ptr<AnchorService> anchors;
  std::unique_ptr<Pipeline> pipeline;
  std::unique_ptr<Authorizer> auth;
  std::unique_ptr<Ingestor> ingestor;
  std::unique_ptr<WsServer> ws;
  std::unique_ptr<omlox::Hub> omlox;
  std::unique_ptr<HttpServer> http;
  std::unique_ptr<BusNode> bus;  // --bus only

  std::thread sim_thread;
  std::mutex sim_mu;
  std::condition_variable sim_cv;
  bool sim_stop = false;
  bool running = false;
  std::string site_path;      // the site file PUT /api/v1/site replaces; "": none (in memory)
  std::mutex site_change_mu;  // one site change at a time

  // PUT /api/v1/site: the file first (nothing changes when it cannot be written), then the
  // engine, the anchors' health and the omlox hub's zones. The simulator keeps the site it
  // started with (a demo feed).
  SiteChangeResult ReplaceSite(core::Site site, std::string_view text) {
    std::lock_guard<std::mutex> lock(site_change_mu);
    SiteChangeResult result;
    if (!site_path.empty()) {
      const core::Status written = WriteFileAtomically(site_path, text);
      if (!written.ok()) return {500, "site file: " + written.message(), "site_not_saved", false};
      result.persisted = true;
    }
    anchors->SetSite(site);
    omlox->SetSite(site);
    if (!pipeline->ReplaceSite(std::move(site), std::chrono::seconds(10))) {
      return {503,
              result.persisted ? "site: saved; the engine is busy and applies it when it gets to it"
                               : "site: the engine is busy or stopping",
              "busy", result.persisted};
    }
    return result;
  }

  // Steps the simulator in real time and submits its reports as if ingested. While the engine is
  // behind (queue deeper than simulate.max_queue_depth) the step's reports are skipped and counted:
  // a demo feed has no one to retry, and a backlog would only make the map lag.
  void RunSimulator(const core::Site& site) {
    sim::SimOptions options;
    options.seed = settings.simulate.seed;
    options.rate_hz = settings.simulate.rate_hz;
    options.item_rate_hz = settings.simulate.item_rate_hz;
    options.reference_rate_hz = settings.simulate.reference_rate_hz;
    options.start_time = db::WallClockNow();
    sim::Simulator simulator(site, options);
    std::vector<sim::SimReport> reports;
    std::vector<core::Measurement> batch;
    while (true) {
      {
        std::unique_lock<std::mutex> lock(sim_mu);
        if (sim_cv.wait_for(lock, std::chrono::milliseconds(50), [&] { return sim_stop; })) return;
      }
      reports.clear();
      simulator.Step(db::WallClockNow(), &reports);
      if (reports.empty()) continue;
      const auto n = static_cast<std::int64_t>(reports.size());
      if (pipeline->queue_depth() > settings.simulate.max_queue_depth) {
        metrics.sim_skipped.fetch_add(n, std::memory_order_relaxed);
        continue;
      }
      batch.clear();
      for (sim::SimReport& r : reports) batch.push_back(std::move(r.m));
      if (pipeline->Submit(std::move(batch), db::WallClockNow()) == SubmitResult::kQueued) {
        metrics.sim_reports.fetch_add(n, std::memory_order_relaxed);
      } else {
        metrics.sim_skipped.fetch_add(n, std::memory_order_relaxed);
      }
      batch = {};
    }
  }
};

Server::Server() : impl_(std::make_unique<Impl>()) {}

Server::~Server() { Stop(); }

core::Status Server::Start(const ServerOptions& options) {
  if (impl_->running) return core::Status::Error("server: already running");
  Impl& s = *impl_;
  const bool with_bus = !options.bus_uri.empty();
  if (!with_bus && options.role != Role::kAll) {
    return core::Status::Error(std::string("--role ") + RoleName(options.role) +
                               ": needs --bus nats://...");
  }
  if (with_bus && options.simulate) {
    return core::Status::Error("--simulate: not with --bus (post the simulator's reports instead)");
  }

  // Settings.
  s.settings = options.settings.value_or(Settings{});
  if (!options.config_path.empty()) {
    const core::Status status = LoadSettingsFile(options.config_path, &s.settings);
    if (!status.ok()) return status;
  }

  // Site.
  core::Site site;
  if (options.site) {
    site = *options.site;
    const core::Status valid = core::ValidateSite(site);
    if (!valid.ok()) return core::Status::Error("site: " + valid.message());
  } else {
    if (options.site_path.empty()) return core::Status::Error("--site: a site file is required");
    std::string text;
    const core::Status read = ReadFile(options.site_path, &text);
    if (!read.ok()) return core::Status::Error("--site " + read.message());
    const core::Status parsed = core::ParseSite(text, &site);
    if (!parsed.ok()) return core::Status::Error(options.site_path + ": " + parsed.message());
  }

  // Storage: db_path is a store URI (--store, or --db as sqlite:FILE) or a file (tests).
  std::string why;
  const bool is_uri = db::ValidStoreUri(options.db_path, &why);
  const std::string store_uri = is_uri ? options.db_path : "sqlite:" + options.db_path;
  const bool is_file = store_uri.rfind("sqlite:", 0) == 0;
  const std::string store_name =
      is_file ? "--db " + store_uri.substr(7) : "--store " + db::RedactStoreUri(store_uri);
  try {
    db::StoreOptions store_options;
    store_options.sqlite.chunk_fixes = s.settings.chunk_fixes;
    store_options.sqlite.chunk_max_age_s = s.settings.chunk_max_age_s;
    store_options.sqlite.checkpoint_pages = s.settings.checkpoint_pages;
    s.store = db::OpenTrackStore(store_uri, store_options);
  } catch (const db::DbError& e) {
    return core::Status::Error(store_name + ": " + e.what());
  }
  db::TrackWriterOptions writer_options;
  writer_options.flush_interval = std::chrono::milliseconds(s.settings.flush_interval_ms);
  writer_options.batch_rows = s.settings.batch_rows;
  writer_options.queue_capacity = s.settings.writer_queue_capacity;
  writer_options.retention_days = s.settings.retention_days;
  writer_options.on_write_seconds = [m = &s.metrics](double v) { m->db_write.Observe(v); };
  s.writer = std::make_unique<db::TrackWriter>(s.store.get(), writer_options);

  // Pipeline, seeded with what the store already has (a restart keeps /positions).
  PipelineOptions pipeline_options;
  pipeline_options.queue_capacity = s.settings.engine_queue_capacity;
  pipeline_options.tick_interval = std::chrono::milliseconds(s.settings.tick_interval_ms);
  s.pipeline = std::make_unique<Pipeline>(site, s.settings.engine, pipeline_options, s.writer.get(),
                                          &s.metrics);
  try {
    s.pipeline->Restore(s.store->LatestFixes(), s.store->Tags());
  } catch (const db::DbError& e) {
    s.pipeline.reset();
    s.writer.reset();
    s.store.reset();
    return core::Status::Error(store_name + ": " + e.what());
  }
  // The omlox hub API (/v2): what its clients create is kept beside the track store.
  s.omlox = std::make_unique<omlox::Hub>(*s.pipeline->site(), s.pipeline.get(),
                                         is_file ? store_uri.substr(7) + ".omlox.json" : "");
  if (core::Status loaded = s.omlox->Load(); !loaded.ok()) {
    s.omlox.reset();
    s.pipeline.reset();
    s.writer.reset();
    s.store.reset();
    return loaded;
  }

  s.auth = std::make_unique<Authorizer>(s.settings.tokens);
  DecodeContext decode;
  // Non-null: each body is checked against the pipeline's site of the moment (Ingestor::Handle).
  decode.site = s.pipeline->site().get();
  decode.strict_tags = s.settings.engine.strict_tags;
  decode.keep_raw = s.settings.store_raw_reports;
  decode.twr_formula = s.settings.engine.twr_formula;
  decode.limits = s.settings.limits;
  DecodeContext ingest_decode = decode;
  if (with_bus) {
    // The bus carries each accepted report's text; an engine node decodes it again.
    ingest_decode.keep_raw = true;
    BusNodeOptions bus_options;
    bus_options.uri = options.bus_uri;
    bus_options.role = options.role;
    bus_options.settings = s.settings.bus;
    const core::Status started =
        BusNode::Create(bus_options, *s.pipeline->site(), s.pipeline.get(), s.writer.get(),
                        s.store.get(), decode, &s.metrics, &s.bus);
    if (!started.ok()) {
      s.pipeline.reset();
      s.writer.reset();
      s.store.reset();
      return started;
    }
  }
  s.ingestor = std::make_unique<Ingestor>(s.pipeline.get(), &s.metrics, ingest_decode);
  if (s.bus) {
    BusNode* node = s.bus.get();
    s.ingestor->SetForwarder([node](const std::vector<core::Measurement>& m,
                                    const std::vector<std::string>& raw,
                                    double recv) { return node->Publish(m, raw, recv); });
    const Ingestor* ingestor = s.ingestor.get();
    node->SetMqttHandler([ingestor](std::string_view body, std::string* reply) {
      IngestReply answer = ingestor->Handle(body, false);
      *reply = std::move(answer.body);
      return answer.status;
    });
  }
  try {
    // Anchor ranges go beside an SQLite track file; a PostgreSQL store keeps none yet.
    s.anchors = std::make_unique<AnchorService>(site, s.settings.anchors,
                                                is_file ? store_uri.substr(7) : std::string());
  } catch (const db::DbError& e) {
    s.pipeline.reset();
    s.writer.reset();
    s.store.reset();
    return core::Status::Error(store_name + ": anchor ranges: " + e.what());
  }
  AnchorService* anchors = s.anchors.get();
  s.ingestor->SetAnchorRangeSink([anchors](const std::vector<core::AnchorRangeReport>& r,
                                           double recv) { return anchors->AddRanges(r, recv); });
  anchors->AttachPipeline(s.pipeline.get());  // health, and the calibration kept across restarts

  // WebSocket port: the HTTP port + 1 by default (a free one when the HTTP port is free).
  WsServerOptions ws_options;
  ws_options.bind = s.settings.http.bind;
  ws_options.port = options.ws_port.value_or(options.http_port == 0 ? 0 : options.http_port + 1);
  ws_options.ws = s.settings.ws;
  ws_options.max_frame_bytes = s.settings.limits.max_body_bytes;
  ws_options.cors_origins = s.settings.cors_origins;
  ws_options.allowed_hosts = s.settings.http.allowed_hosts;
  s.ws = std::make_unique<WsServer>(ws_options, s.auth.get(), s.ingestor.get(), s.pipeline.get(),
                                    &s.metrics);
  WsServer* ws = s.ws.get();
  ws->SetOmlox(s.omlox.get(), s.settings.omlox.omit_subscription_id);
  BusNode* node = s.bus.get();
  const bool publish_fixes = node != nullptr && options.role != Role::kApi;
  s.pipeline->SetOutputSink([ws, node, publish_fixes](const core::EngineOutput& out) {
    ws->Publish(out);
    if (publish_fixes) node->PublishFixes(out);
  });

  HttpContext http;
  http.settings = &s.settings;
  http.pipeline = s.pipeline.get();
  http.ingestor = s.ingestor.get();
  http.auth = s.auth.get();
  http.metrics = &s.metrics;
  http.store = s.store.get();
  http.writer = s.writer.get();
  http.omlox = s.omlox.get();
  http.ws_port = [ws] { return ws->port(); };
  http.web_root = s.settings.web_root.empty() ? DefaultWebRoot() : s.settings.web_root;
  http.anchors = anchors;
  http.omlox_socket = [ws](int fd, std::string buffered) { ws->Adopt(fd, std::move(buffered)); };
  http.bus = s.bus.get();
  s.site_path = options.site ? std::string() : options.site_path;
  http.replace_site = [&s](core::Site next, std::string_view text) {
    return s.ReplaceSite(std::move(next), text);
  };
  s.http = std::make_unique<HttpServer>(http, s.settings.http.bind, options.http_port);

  s.pipeline->Start();
  s.anchors->Start([ws](std::string message) { ws->PublishMessage(std::move(message)); });
  s.running = true;  // from here on Stop() unwinds whatever started
  core::Status status = s.ws->Start();
  if (status.ok()) status = s.http->Start();
  if (status.ok() && s.bus) status = s.bus->Run();
  if (!status.ok()) {
    Stop();
    return status;
  }
  if (options.simulate) {
    s.sim_thread = std::thread([&s, sim_site = s.pipeline->site()] { s.RunSimulator(*sim_site); });
  }
  if (!options.quiet) {
    std::printf("rtls-server: site \"%s\" (%zu anchors, %zu tags, %zu zones), db %s\n",
                site.name.c_str(), site.anchors.size(), site.tags.size(), site.zones.size(),
                db::RedactStoreUri(store_uri).c_str());
    if (s.bus) {
      std::printf("rtls-server: role %s on bus %s (%d shards)\n", RoleName(options.role),
                  options.bus_uri.c_str(), s.settings.bus.shards);
    }
    std::printf(
        "rtls-server: HTTP on port %d (/api/v1, /v2 and /v2/ws/socket), WebSocket on port %d "
        "(/ws/live, /ws/ingest)%s\n",
        s.http->port(), s.ws->port(), options.simulate ? ", simulating" : "");
    std::printf("rtls-server: open http://localhost:%d/\n", s.http->port());
    std::fflush(stdout);
  }
  return core::Status::Ok();
}

void Server::Stop() {
  Impl& s = *impl_;
  if (!s.running) return;
  s.running = false;
  {
    std::lock_guard<std::mutex> lock(s.sim_mu);
    s.sim_stop = true;
  }
  s.sim_cv.notify_all();
  if (s.sim_thread.joinable()) s.sim_thread.join();
  // Stop the doors first (no new reports), then drain: engine queue, then the writer's queue.
  if (s.http) s.http->Stop();
  if (s.ws) s.ws->Stop();
  if (s.anchors) s.anchors->Stop();
  // The bus before the pipeline: an engine's shards finish (committed, acked) what they fetched.
  if (s.bus) s.bus->Stop();
  if (s.pipeline) s.pipeline->Stop();
  if (s.writer) s.writer->Stop();
  s.http.reset();
  s.ws.reset();
  s.ingestor.reset();
  s.bus.reset();
  s.pipeline.reset();
  s.anchors.reset();
  s.writer.reset();
  s.store.reset();
}

int Server::http_port() const { return impl_->http ? impl_->http->port() : 0; }
int Server::ws_port() const { return impl_->ws ? impl_->ws->port() : 0; }
const Settings& Server::settings() const { return impl_->settings; }
Metrics& Server::metrics() { return impl_->metrics; }

bool Server::WaitIdle(int timeout_ms) {
  if (!impl_->pipeline) return false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(timeout_ms);
  if (!impl_->pipeline->WaitProcessed(std::chrono::milliseconds(timeout_ms))) return false;
  const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
      deadline - std::chrono::steady_clock::now());
  if (left.count() <= 0) return false;
  return impl_->writer->Flush(left);
}

}  // namespace rtls::server
