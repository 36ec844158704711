// The ingest path stage by stage, in process, on pre-generated NDJSON bodies (issue #6):
//   decode   DecodeReports on 1000-report NDJSON bodies           reports/s on one core
//   engine   Engine::Push + Tick (tracker on)                      fixes/s on one core
//   encode   AppendFixJson into live-feed messages                  fixes/s on one core
//   pipeline Ingestor::Handle (decode + Submit) -> Pipeline worker -> TrackWriter on a temp SQLite
//            file + the WebSocket hub (encodes every 100 ms batch) fixes/s end to end
// A plain program that prints figures (nothing asserts a time). Seeded; the figures depend on the
// machine and on what else runs on it.
//   ingest_bench [--tags N] [--epochs E] [--anchors A] [--kind unknown|agv] [--seed S]
//                [--stage all|decode|engine|encode|pipeline] [--reps R]
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "core/engine.h"
#include "core/fix_json.h"
#include "core/site.h"
#include "db/sqlite_track_store.h"
#include "db/track_writer.h"
#include "server/auth.h"
#include "server/codec.h"
#include "server/ingest.h"
#include "server/metrics.h"
#include "server/pipeline.h"
#include "server/ws_server.h"

namespace {

using namespace rtls;
using Clock = std::chrono::steady_clock;

struct Args {
  int tags = 10000;
  int epochs = 10;
  int anchors = 8;
  bool agv = false;
  std::uint64_t seed = 1;
  std::string stage = "all";
  int reps = 3;
  int body_reports = 1000;
  bool db = true;  // --db off: the pipeline without storage (to tell its cost from the rest)
};

// This thread's CPU time, s: the single-thread stages report it, as the machine may be shared (the
// wall time then grows with the others' load, the CPU time much less).
double CpuNow() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

double ProcessCpuNow() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

long RssKb() {
  std::FILE* f = std::fopen("/proc/self/status", "r");
  if (f == nullptr) return 0;
  char line[256];
  long kb = 0;
  while (std::fgets(line, sizeof line, f)) {
    if (std::strncmp(line, "VmRSS:", 6) == 0) kb = std::atol(line + 6);
  }
  std::fclose(f);
  return kb;
}

// An 80 x 50 m hall, anchors on the walls at 3-3.5 m (2D solves at the tag height), nine aisles,
// two zones; with --kind agv every tag is listed as an AGV at 0.6 m (lane constraint on).
core::Site MakeSite(const Args& a) {
  core::Site s;
  s.name = "bench";
  s.bounds_min = core::Vec2(0, 0);
  s.bounds_max = core::Vec2(80, 50);
  s.tag_height = 1.0;
  const double ring[][2] = {{0, 0},  {40, 0}, {80, 0},  {80, 25}, {80, 50}, {40, 50},
                            {0, 50}, {0, 25}, {20, 25}, {60, 25}, {20, 0},  {60, 50}};
  for (int i = 0; i < a.anchors && i < 12; ++i) {
    s.anchors.push_back({"BS" + std::to_string(i + 1),
                         core::Vec3(ring[i][0], ring[i][1], 3.0 + 0.5 * (i % 2)), 0.0});
  }
  for (int k = 0; k < 9; ++k) {
    core::Aisle aisle;
    aisle.id = "A" + std::to_string(k + 1);
    aisle.polyline = {core::Vec2(2, 5.0 + 5.0 * k), core::Vec2(78, 5.0 + 5.0 * k)};
    aisle.width = 3.0;
    s.aisles.push_back(aisle);
  }
  s.zones.push_back({"Z1",
                     "West",
                     {core::Vec2(0, 0), core::Vec2(40, 0), core::Vec2(40, 50), core::Vec2(0, 50)},
                     {}});
  s.zones.push_back({"Z2",
                     "East",
                     {core::Vec2(40, 0), core::Vec2(80, 0), core::Vec2(80, 50), core::Vec2(40, 50)},
                     {}});
  if (a.agv) {
    for (int i = 0; i < a.tags; ++i) {
      core::TagInfo t;
      t.id = "tag-" + std::to_string(i);
      t.kind = core::TagKind::kAgv;
      t.height = 0.6;
      s.tags.push_back(t);
    }
  }
  return s;
}

void AppendFixed(double v, int decimals, std::string* out) {
  char buf[48];
  const int n = std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
  out->append(buf, static_cast<std::size_t>(n));
}

// Every tag drives along an aisle at 1-2 m/s; each epoch is one `ranges` report (10 Hz) with all
// anchors, 3 cm noise and the DW1000 powers (LOS: rssi - fp_rssi of 1-3 dB).
std::vector<std::string> MakeBodies(const core::Site& site, const Args& a, std::size_t* reports) {
  std::mt19937_64 rng(a.seed);
  std::normal_distribution<double> noise(0.0, 0.03);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  struct Tag {
    double x, y, v;
  };
  std::vector<Tag> tags(static_cast<std::size_t>(a.tags));
  for (auto& t : tags) {
    t.x = 4 + 72 * u(rng);
    t.y = 5.0 + 5.0 * std::floor(9 * u(rng));
    t.v = (u(rng) < 0.5 ? -1 : 1) * (1.0 + u(rng));
  }
  const double height = a.agv ? 0.6 : site.tag_height;
  const double t0 = 1765600000.0;
  std::vector<std::string> bodies;
  std::string body;
  int in_body = 0;
  *reports = 0;
  for (int k = 0; k < a.epochs; ++k) {
    for (int i = 0; i < a.tags; ++i) {
      Tag& tag = tags[static_cast<std::size_t>(i)];
      const double t = t0 + 0.1 * k + 0.0001 * (i % 1000);
      tag.x += 0.1 * tag.v;
      if (tag.x < 3 || tag.x > 77) tag.v = -tag.v;
      body += "{\"type\":\"ranges\",\"tag\":\"tag-" + std::to_string(i) + "\",\"t\":";
      AppendFixed(t, 4, &body);
      body += ",\"ranges\":[";
      for (std::size_t j = 0; j < site.anchors.size(); ++j) {
        const core::Vec3 p(tag.x, tag.y, height);
        const double d = (site.anchors[j].pos - p).norm() + noise(rng);
        if (j > 0) body.push_back(',');
        body += "{\"anchor\":\"" + site.anchors[j].id + "\",\"d\":";
        AppendFixed(std::max(0.0, d), 3, &body);
        const double rssi = -75.0 - 0.2 * d;
        body += ",\"rssi\":";
        AppendFixed(rssi, 1, &body);
        body += ",\"fp_rssi\":";
        AppendFixed(rssi - 1.0 - 2.0 * u(rng), 1, &body);
        body.push_back('}');
      }
      body += "]}\n";
      ++*reports;
      if (++in_body == a.body_reports) {
        bodies.push_back(std::move(body));
        body.clear();
        in_body = 0;
      }
    }
  }
  if (!body.empty()) bodies.push_back(std::move(body));
  return bodies;
}

server::DecodeContext Context(const core::Site& site) {
  server::DecodeContext c;
  c.site = &site;
  return c;
}

void StageDecode(const core::Site& site, const std::vector<std::string>& bodies,
                 std::size_t reports, int reps) {
  const server::DecodeContext context = Context(site);
  double best = 1e300;
  std::size_t accepted = 0;
  for (int r = 0; r < reps; ++r) {
    accepted = 0;
    const double start = CpuNow();
    for (const std::string& b : bodies)
      accepted += server::DecodeReports(b, true, context).measurements.size();
    best = std::min(best, CpuNow() - start);
  }
  std::printf(
      "decode    %9.0f reports/s  (thread CPU %.2f us/report, %zu of %zu accepted, best of %d)\n",
      static_cast<double>(reports) / best, 1e6 * best / static_cast<double>(reports), accepted,
      reports, reps);
}

std::vector<core::Fix> StageEngine(const core::Site& site, const std::vector<std::string>& bodies,
                                   int reps, int tag_count) {
  const server::DecodeContext context = Context(site);
  std::vector<core::Measurement> all;
  for (const std::string& b : bodies) {
    server::DecodeResult d = server::DecodeReports(b, true, context);
    for (auto& m : d.measurements) all.push_back(std::move(m));
  }
  std::vector<core::Fix> fixes;
  double best = 1e300;
  long rss_growth = 0;
  for (int r = 0; r < reps; ++r) {
    fixes.clear();
    const long rss0 = RssKb();
    core::Engine engine(site);
    core::EngineOutput out;
    const double start = CpuNow();
    for (std::size_t i = 0; i < all.size(); ++i) {
      const double t = std::visit([](const auto& v) { return v.t; }, all[i]);
      (void)engine.Push(all[i], t, &out);
      if (i % 200 == 199) engine.Tick(t, &out);
      if (out.fixes.size() >= 512) {
        for (auto& f : out.fixes) fixes.push_back(std::move(f));
        out.fixes.clear();
        out.events.clear();
      }
    }
    engine.Flush(&out);
    for (auto& f : out.fixes) fixes.push_back(std::move(f));
    best = std::min(best, CpuNow() - start);
    rss_growth = RssKb() - rss0;
  }
  std::printf(
      "engine    %9.0f fixes/s    (thread CPU %.2f us/fix, %zu fixes of %zu reports, best of %d)\n",
      static_cast<double>(fixes.size()) / best, 1e6 * best / static_cast<double>(fixes.size()),
      fixes.size(), all.size(), reps);
  // The fixes the bench keeps (for the encode stage) are not the engine's: their vector is
  // subtracted (its strings are short enough to live inside it).
  const double kept_kb = static_cast<double>(fixes.capacity() * sizeof(core::Fix)) / 1024.0;
  std::printf(
      "          engine RSS growth %ld kB, %.0f kB without the bench's fixes: %.0f B a tag\n",
      rss_growth, static_cast<double>(rss_growth) - kept_kb,
      1024.0 * (static_cast<double>(rss_growth) - kept_kb) / static_cast<double>(tag_count));
  return fixes;
}

void StageEncode(const std::vector<core::Fix>& fixes, int reps) {
  double best = 1e300;
  std::size_t bytes = 0;
  for (int r = 0; r < reps; ++r) {
    bytes = 0;
    const double start = CpuNow();
    std::string msg;
    for (std::size_t i = 0; i < fixes.size(); i += 2000) {
      msg.clear();
      msg += "{\"type\":\"fixes\",\"fixes\":[";
      for (std::size_t j = i; j < std::min(fixes.size(), i + 2000); ++j) {
        if (j > i) msg.push_back(',');
        core::AppendFixJson(fixes[j], &msg);
      }
      msg += "]}";
      bytes += msg.size();
    }
    best = std::min(best, CpuNow() - start);
  }
  std::printf("encode    %9.0f fixes/s    (thread CPU %.2f us/fix, %.0f B/fix, best of %d)\n",
              static_cast<double>(fixes.size()) / best,
              1e6 * best / static_cast<double>(fixes.size()),
              static_cast<double>(bytes) / static_cast<double>(fixes.size()), reps);
}

void StagePipeline(const core::Site& site, const std::vector<std::string>& bodies,
                   std::size_t reports, bool with_db) {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("ingest_bench_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  {
    db::SqliteTrackStore store((dir / "bench.db").string());
    db::TrackWriterOptions wo;  // the server's defaults: 200 ms flush, 1000 rows, 200000 queued
    db::TrackWriter writer(&store, wo);
    server::Metrics metrics;
    server::PipelineOptions po;
    po.queue_capacity = 20000;  // engine_queue_capacity's default
    server::Pipeline pipeline(site, core::EngineOptions{}, po, with_db ? &writer : nullptr,
                              &metrics);
    server::Authorizer auth(server::Tokens{});
    server::Ingestor ingestor(&pipeline, &metrics, Context(*pipeline.site()));
    server::WsServerOptions wso;
    wso.bind = "127.0.0.1";
    server::WsServer ws(wso, &auth, &ingestor, &pipeline, &metrics);
    pipeline.SetOutputSink([&ws](const core::EngineOutput& out) { ws.Publish(out); });
    pipeline.Start();
    if (!ws.Start().ok()) std::printf("pipeline: ws hub did not start\n");
    const long rss0 = RssKb();
    std::size_t retries = 0;
    const double cpu0 = ProcessCpuNow();
    const auto start = Clock::now();
    for (const std::string& b : bodies) {
      while (true) {
        const server::IngestReply reply = ingestor.Handle(b, true);
        if (reply.status == 202) break;
        if (reply.status != 503) {
          std::printf("pipeline: body answered %d: %s\n", reply.status, reply.body.c_str());
          break;
        }
        ++retries;
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
      }
    }
    const auto submitted = Clock::now();
    pipeline.WaitProcessed(std::chrono::seconds(600));
    const auto processed = Clock::now();
    writer.Flush(std::chrono::seconds(600));
    const auto stored = Clock::now();
    db::TrackWriterStats st = writer.stats();
    if (!with_db) st.fixes_written = metrics.fixes.load();
    const double total = Seconds(start, stored);
    const double cpu = ProcessCpuNow() - cpu0;
    std::printf(
        "pipeline  %9.0f fixes/s    end to end, decode + engine + %s hub (%lld fixes "
        "out of %zu reports in %.2f s; submitted %.2f s, processed %.2f s; %zu 503 retries)\n",
        static_cast<double>(st.fixes_written) / total, with_db ? "SQLite +" : "(no db)",
        static_cast<long long>(st.fixes_written), reports, total, Seconds(start, submitted),
        Seconds(start, processed), retries);
    std::printf(
        "          process CPU %.2f s: %.2f us of CPU a fix, all threads (%.0f fixes per CPU-s)\n",
        cpu, 1e6 * cpu / static_cast<double>(st.fixes_written),
        static_cast<double>(st.fixes_written) / cpu);
    std::printf("          RSS growth %ld kB (%.0f B a tag); db avg write %.1f ms, max %.1f ms\n",
                RssKb() - rss0, 1024.0 * static_cast<double>(RssKb() - rss0) / 10000.0,
                st.avg_write_ms, st.max_write_ms);
    ws.Stop();
    pipeline.Stop();
    writer.Stop();
  }
  fs::remove_all(dir);
}

}  // namespace

int main(int argc, char** argv) {
  Args a;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string k = argv[i];
    const char* v = argv[i + 1];
    if (k == "--tags")
      a.tags = std::atoi(v);
    else if (k == "--epochs")
      a.epochs = std::atoi(v);
    else if (k == "--anchors")
      a.anchors = std::atoi(v);
    else if (k == "--kind")
      a.agv = std::string(v) == "agv";
    else if (k == "--seed")
      a.seed = std::strtoull(v, nullptr, 10);
    else if (k == "--stage")
      a.stage = v;
    else if (k == "--reps")
      a.reps = std::atoi(v);
    else if (k == "--db")
      a.db = std::string(v) != "off";
    else {
      std::fprintf(stderr, "unknown option %s\n", k.c_str());
      return 2;
    }
  }
  const core::Site site = MakeSite(a);
  std::size_t reports = 0;
  const std::vector<std::string> bodies = MakeBodies(site, a, &reports);
  std::size_t bytes = 0;
  for (const auto& b : bodies) bytes += b.size();
  std::printf(
      "ingest_bench: %d tags (%s) x %d epochs, %zu anchors, %zu bodies of %d reports "
      "(%.0f B/report), seed %llu\n",
      a.tags, a.agv ? "agv" : "unknown", a.epochs, site.anchors.size(), bodies.size(),
      a.body_reports, static_cast<double>(bytes) / static_cast<double>(reports),
      static_cast<unsigned long long>(a.seed));
  const bool all = a.stage == "all";
  if (all || a.stage == "decode") StageDecode(site, bodies, reports, a.reps);
  std::vector<core::Fix> fixes;
  if (all || a.stage == "engine" || a.stage == "encode")
    fixes = StageEngine(site, bodies, all ? 1 : a.reps, a.tags);
  if (all || a.stage == "encode") StageEncode(fixes, a.reps);
  if (all || a.stage == "pipeline") StagePipeline(site, bodies, reports, a.db);
  return 0;
}
