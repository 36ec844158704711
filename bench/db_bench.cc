// Storage figures on this machine (nothing asserts a time; run it on an idle machine, or read the
// CPU figures, which depend less on what else runs):
//   insert   rows/s of direct 1000-row transactions and through the TrackWriter, beside a reader
//   size     database bytes per million fixes (after a checkpoint)
//   query    one tag's hour of 10 Hz track (36 000 fixes): the store read, the Fix JSON encoding,
//            and the REST answer's body as the server builds it, each alone (medians)
//   export   rows/s of each format in-process (to a sink that counts bytes)
//   rest     with --server: the real rtls-server on the same file, over HTTP on 127.0.0.1: the
//            track endpoint (ms, median) and the export in each format (rows/s, body read whole)
// Usage: db_bench [--rows N (1000000)] [--dir D (/tmp)] [--reps N (9)]
//                 [--only insert,size,query,export,rest] [--server PATH --site FILE] [--keep]
//                 [--tags N (rows / 36000)] [--chunk-fixes N (the store's default)]
//                 [--store URI (a SQLite file in --dir)] [--batch N (1000)]
// --store postgresql://... measures PgTrackStore instead (give it an empty database: the rows are
// written into it and left there; "size" is SQLite's only); --batch sets the rows of each direct
// transaction of the insert section.
// Deterministic data (no random numbers): N rows over N / 36000 tags, 10 Hz, interleaved by time.
// --tags spreads them over more tags (10000: a large warehouse's write pattern; the query section
// then reads one tag's whole track, shorter than an hour).
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <functional>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "core/fix_json.h"
#include "db/export.h"
#include "db/open_track_store.h"
#include "db/sqlite_track_store.h"
#include "db/track_json.h"
#include "db/track_writer.h"
#include "server/httplib_include.h"
#include "server/wire.h"

namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// CPU seconds of the whole process (all threads), or of the calling thread.
double CpuSeconds(clockid_t clock = CLOCK_PROCESS_CPUTIME_ID) {
  timespec ts{};
  clock_gettime(clock, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
double ThreadCpuSeconds() { return CpuSeconds(CLOCK_THREAD_CPUTIME_ID); }

constexpr double kT0 = 1765600000.0;
constexpr double kRate = 10.0;  // Hz per tag
constexpr int kHour = 36000;    // fixes per tag per hour at 10 Hz

// Values as the engine makes them: full-precision positions and covariances (17 significant
// digits, the expensive case for the shortest round-trip text), not round decimals.
rtls::core::Fix MakeFix(int tag, int i) {
  rtls::core::Fix f;
  f.tag = "agv-" + std::to_string(tag);
  f.t = kT0 + i / kRate;
  const double a = 0.001 * i + tag;
  f.pos = rtls::core::Vec3(30.0 + 20.0 * std::sin(a), 23.0 + 15.0 * std::cos(0.7 * a), 0.6);
  const double s = 9e-4 * (1.0 + 0.3 * std::sin(0.1 * a));
  f.cov << s, 1e-4 * std::cos(a), 0, 1e-4 * std::cos(a), 1.1 * s, 0, 0, 0, 0;
  f.zone = (i / 600) % 2 == 0 ? "Z1" : "";
  f.anchors = 5;
  if (i % 10 == 0) f.rejected = {"BS4"};
  f.residual = 0.021 * (1.0 + 0.5 * std::sin(3.0 * a));
  f.source = rtls::core::FixSource::kRanges;
  f.filtered = true;
  return f;
}

void RemoveDb(const std::string& path) {
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
}

long long FileBytes(const std::string& path) {
  struct stat st {};
  return stat(path.c_str(), &st) == 0 ? static_cast<long long>(st.st_size) : 0;
}

struct Median {
  std::vector<double> v;
  void Add(double x) { v.push_back(x); }
  double Get() {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[v.size() / 2];
  }
  double Min() {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v.front();
  }
  // The nearest-rank percentile `p` (0..100).
  double Percentile(double p) {
    std::sort(v.begin(), v.end());
    if (v.empty()) return 0.0;
    const std::size_t rank =
        static_cast<std::size_t>(std::ceil(p / 100.0 * static_cast<double>(v.size())));
    return v[std::min(v.size() - 1, rank > 0 ? rank - 1 : 0)];
  }
};

struct Args {
  long rows = 1000000;
  std::string dir = "/tmp";
  int reps = 9;
  std::set<std::string> only;
  std::string server;
  std::string site;
  bool keep = false;    // --keep: leave the database file for a look afterwards
  int tags = 0;         // --tags: 0 = rows / kHour
  int chunk_fixes = 0;  // --chunk-fixes: 0 = SqliteOptions' default
  std::string store;    // --store: a store URI; "" = a SQLite file in `dir`
  int batch = 1000;     // --batch: rows of a direct transaction in the insert section
  bool Want(const std::string& what) const { return only.empty() || only.count(what) > 0; }
};

bool ParseArgs(int argc, char** argv, Args* args) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&](const char* name) -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "db_bench: %s needs a value\n", name);
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--rows") {
      args->rows = std::atol(value("--rows"));
    } else if (a == "--dir") {
      args->dir = value("--dir");
    } else if (a == "--reps") {
      args->reps = std::max(1, std::atoi(value("--reps")));
    } else if (a == "--only") {
      std::stringstream ss(value("--only"));
      for (std::string w; std::getline(ss, w, ',');) args->only.insert(w);
    } else if (a == "--server") {
      args->server = value("--server");
    } else if (a == "--keep") {
      args->keep = true;
    } else if (a == "--site") {
      args->site = value("--site");
    } else if (a == "--tags") {
      args->tags = std::max(1, std::atoi(value("--tags")));
    } else if (a == "--store") {
      args->store = value("--store");
    } else if (a == "--batch") {
      args->batch = std::max(1, std::atoi(value("--batch")));
    } else if (a == "--chunk-fixes") {
      args->chunk_fixes = std::max(1, std::atoi(value("--chunk-fixes")));
    } else {
      std::fprintf(stderr, "db_bench: unknown argument %s (see the comment at the top)\n",
                   a.c_str());
      return false;
    }
  }
  if (args->rows < kHour) args->rows = kHour;
  return true;
}

// The real server as a child process on `db`; its HTTP port from its "listening" line.
class ServerProcess {
 public:
  ServerProcess(const Args& args, const std::string& db) {
    int out[2];
    if (pipe(out) != 0) return;
    pid_ = fork();
    if (pid_ == 0) {
      dup2(out[1], 1);
      close(out[0]);
      execl(args.server.c_str(), args.server.c_str(), "--site", args.site.c_str(), "--store",
            db.c_str(), "--port", "0", "--ws-port", "0", static_cast<char*>(nullptr));
      _exit(127);
    }
    close(out[1]);
    FILE* f = fdopen(out[0], "r");
    char line[512];
    while (f != nullptr && std::fgets(line, sizeof line, f) != nullptr) {
      // "rtls-server: HTTP on 0.0.0.0:PORT ..." or similar: the first ":<digits>" after "HTTP".
      const char* http = std::strstr(line, "HTTP");
      if (http == nullptr) http = std::strstr(line, "http");
      if (http == nullptr) continue;
      const char* colon = std::strrchr(http, ':');
      if (colon != nullptr) port_ = std::atoi(colon + 1);
      if (port_ > 0) break;
    }
    // Keep draining its output so it never blocks on a full pipe.
    drain_ = std::thread([f] {
      char buf[512];
      while (f != nullptr && std::fgets(buf, sizeof buf, f) != nullptr) {
      }
      if (f != nullptr) std::fclose(f);
    });
  }
  ~ServerProcess() {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      int status = 0;
      waitpid(pid_, &status, 0);
    }
    if (drain_.joinable()) drain_.join();
  }
  int port() const { return port_; }
  // The child's user + system CPU seconds so far (/proc/PID/stat).
  double CpuSeconds() const {
    FILE* f = std::fopen(("/proc/" + std::to_string(pid_) + "/stat").c_str(), "r");
    if (f == nullptr) return 0.0;
    char buf[1024];
    const std::size_t n = std::fread(buf, 1, sizeof buf - 1, f);
    std::fclose(f);
    buf[n] = 0;
    const char* p = std::strrchr(buf, ')');  // fields after the command name
    unsigned long utime = 0, stime = 0;
    if (p == nullptr || std::sscanf(p + 2, "%*c %*d %*d %*d %*d %*d %*u %*u %*u %*u %*u %lu %lu",
                                    &utime, &stime) != 2) {
      return 0.0;
    }
    return static_cast<double>(utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
  }

 private:
  pid_t pid_ = -1;
  int port_ = 0;
  std::thread drain_;
};

void BenchInsert(rtls::db::TrackStore& store, int tags, int per_tag, int batch_rows) {
  // 1. Direct batches of 1000 rows (--batch), interleaved by time as a live feed writes them, while
  // another thread reads one tag's recent track every 100 ms (a dashboard): the WAL must let both
  // go on.
  std::atomic<bool> done{false};
  std::atomic<long> reads{0};
  std::thread reader([&] {
    while (!done.load()) {
      store.Track("agv-0", kT0, kT0 + 1e9, 100);
      reads.fetch_add(1);
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
  });
  rtls::db::WriteBatch batch;
  long written = 0;
  Median commit_ms;
  const Clock::time_point start = Clock::now();
  const double cpu0 = ThreadCpuSeconds();
  for (int i = 0; i < per_tag; ++i) {
    for (int tag = 0; tag < tags; ++tag) {
      batch.fixes.push_back(MakeFix(tag, i));
      if (batch.fixes.size() == static_cast<std::size_t>(batch_rows)) {
        const Clock::time_point t0 = Clock::now();
        store.Write(batch);
        commit_ms.Add(Seconds(Clock::now() - t0) * 1e3);
        written += batch_rows;
        batch.fixes.clear();
      }
    }
  }
  if (!batch.fixes.empty()) {
    written += static_cast<long>(batch.fixes.size());
    store.Write(batch);
  }
  const double s = Seconds(Clock::now() - start);
  const double cpu = ThreadCpuSeconds() - cpu0;
  done = true;
  reader.join();
  const double worst =
      commit_ms.v.empty() ? 0.0 : *std::max_element(commit_ms.v.begin(), commit_ms.v.end());
  std::printf(
      "insert, direct %d-row transactions: %ld rows in %.2f s = %.0f rows/s wall; writer thread "
      "CPU %.2f s = %.0f rows per CPU-s (fix generation included); transaction median %.2f ms, "
      "max %.2f ms; %ld reads beside it\n",
      batch_rows, written, s, static_cast<double>(written) / s, cpu,
      static_cast<double>(written) / cpu, commit_ms.Get(), worst, reads.load());

  // 2. Through the TrackWriter (its thread, queue and batching), 200 000 more rows of 20 fresh
  // tags.
  {
    rtls::db::TrackWriterOptions options;
    rtls::db::TrackWriter writer(&store, options);
    const int n = 200000;
    std::vector<rtls::core::Fix> fixes;
    std::vector<std::vector<rtls::core::Fix>> prepared;
    for (int i = 0; i < n; ++i) {
      fixes.push_back(MakeFix(1000 + i % 20, i / 20));
      if (fixes.size() == 100) {
        prepared.push_back(std::move(fixes));
        fixes.clear();
      }
    }
    const Clock::time_point start2 = Clock::now();
    const double cpu1 = CpuSeconds();
    for (auto& p : prepared) {
      while (!writer.TryEnqueue(std::move(p))) writer.Flush(std::chrono::milliseconds(100));
    }
    writer.Flush(std::chrono::seconds(60));
    const double s2 = Seconds(Clock::now() - start2);
    const double cpu2 = CpuSeconds() - cpu1;
    const rtls::db::TrackWriterStats st = writer.stats();
    std::printf(
        "insert, TrackWriter (100-fix enqueues): %d rows in %.2f s = %.0f rows/s wall, %.0f rows "
        "per CPU-s; %lld transactions, latency avg %.2f ms, max %.2f ms\n",
        n, s2, n / s2, n / cpu2, static_cast<long long>(st.batches), st.avg_write_ms,
        st.max_write_ms);
  }
}

void BenchQuery(const Args& args, rtls::db::TrackStore& store, int tags) {
  Median ms, cpu_ms, enc_ms, json_ms, json_cpu;
  std::size_t points = 0, bytes = 0;
  std::string out;
  for (int rep = 0; rep < args.reps; ++rep) {
    const std::string tag = "agv-" + std::to_string(rep % tags);
    const Clock::time_point start = Clock::now();
    const double cpu0 = ThreadCpuSeconds();
    const rtls::db::TrackPage page = store.Track(tag, kT0, kT0 + 3600.0, kHour + 10);
    ms.Add(Seconds(Clock::now() - start) * 1e3);
    cpu_ms.Add((ThreadCpuSeconds() - cpu0) * 1e3);
    points = page.points.size();
    // The Fix JSON encoding alone, of the Fix values just read.
    out.clear();
    const double cpu1 = ThreadCpuSeconds();
    for (const rtls::core::Fix& f : page.points) {
      rtls::core::AppendFixJson(f, &out);
      out.push_back(',');
    }
    enc_ms.Add((ThreadCpuSeconds() - cpu1) * 1e3);
    // The REST answer's body as the server builds it (the store read and the encoding together).
    const Clock::time_point start2 = Clock::now();
    const double cpu2 = ThreadCpuSeconds();
    std::string body;
    rtls::server::AppendTrackJson(
        tag,
        [&](std::string* o) {
          const rtls::db::TrackJsonPage p =
              store.AppendTrackPoints(tag, kT0, kT0 + 3600.0, kHour + 10, o);
          return rtls::server::TrackPoints{p.points, p.next};
        },
        &body);
    json_ms.Add(Seconds(Clock::now() - start2) * 1e3);
    json_cpu.Add((ThreadCpuSeconds() - cpu2) * 1e3);
    bytes = body.size();
  }
  std::printf(
      "query, one tag's hour (%zu points): store read as Fix values median %.2f ms (CPU %.2f ms); "
      "Fix JSON encoding alone CPU %.2f ms; REST body (server::AppendTrackJson, %.1f MB) median "
      "%.2f ms, p99 %.2f ms (CPU median %.2f ms, min %.2f)\n",
      points, ms.Get(), cpu_ms.Get(), enc_ms.Get(), static_cast<double>(bytes) / 1e6, json_ms.Get(),
      json_ms.Percentile(99), json_cpu.Get(), json_cpu.Min());
  const Clock::time_point start = Clock::now();
  const std::vector<rtls::core::Fix> latest = store.LatestFixes();
  std::printf("query, latest fix of %zu tags: %.2f ms\n", latest.size(),
              Seconds(Clock::now() - start) * 1e3);
}

void BenchExport(const Args& args, rtls::db::TrackStore& store, int tags) {
  for (rtls::db::ExportFormat format :
       {rtls::db::ExportFormat::kCsv, rtls::db::ExportFormat::kNdjson,
        rtls::db::ExportFormat::kGeoJson}) {
    rtls::db::ExportRequest request;
    request.format = format;
    for (int tag = 0; tag < tags; ++tag) request.tags.push_back("agv-" + std::to_string(tag));
    Median rate, cpu_rate;
    std::size_t bytes = 0;
    long long rows = 0;
    for (int rep = 0; rep < std::max(1, args.reps / 3); ++rep) {
      bytes = 0;
      const Clock::time_point start = Clock::now();
      const double cpu0 = ThreadCpuSeconds();
      const rtls::db::ExportResult result =
          rtls::db::ExportTracks(store, request, [&](std::string_view chunk) {
            bytes += chunk.size();
            return true;
          });
      const double s = Seconds(Clock::now() - start);
      const double cpu = ThreadCpuSeconds() - cpu0;
      rows = result.rows;
      rate.Add(static_cast<double>(rows) / s);
      cpu_rate.Add(static_cast<double>(rows) / cpu);
    }
    std::printf(
        "export %-7s in-process: %lld rows, %.1f MB, median %.0f rows/s wall, %.0f rows per "
        "CPU-s\n",
        rtls::db::ExportFormatName(format), rows, static_cast<double>(bytes) / 1e6, rate.Get(),
        cpu_rate.Get());
  }
}

void BenchRest(const Args& args, const std::string& path, int tags) {
  ServerProcess server(args, path);
  if (server.port() <= 0) {
    std::printf("rest: the server did not start (--server %s --site %s)\n", args.server.c_str(),
                args.site.c_str());
    return;
  }
  httplib::Client client("127.0.0.1", server.port());
  client.set_read_timeout(120, 0);
  client.set_keep_alive(true);
  // The first requests meet cold memory: each of the server's HTTP workers (16 by default) builds
  // its answer in its own buffer, and each read connection maps the file's pages on first touch
  // (page faults are expensive on this VM). They are reported apart from the warm ones after them.
  constexpr int kCold = 16;
  Median cold_ms, ms;
  std::size_t bytes = 0;
  int status = 0;
  double server_cpu0 = 0.0;
  for (int rep = 0; rep < kCold + args.reps; ++rep) {
    if (rep == kCold) server_cpu0 = server.CpuSeconds();
    const std::string url =
        "/api/v1/tags/agv-" + std::to_string(rep % tags) + "/track?from=" + std::to_string(kT0) +
        "&to=" + std::to_string(kT0 + 3600.0) + "&limit=" + std::to_string(kHour + 10);
    const Clock::time_point start = Clock::now();
    const httplib::Result res = client.Get(url);
    const double t = Seconds(Clock::now() - start) * 1e3;
    status = res ? res->status : -1;
    if (!res || res->status != 200) break;
    bytes = res->body.size();
    (rep < kCold ? cold_ms : ms).Add(t);
  }
  const double server_cpu_ms = (server.CpuSeconds() - server_cpu0) * 1e3 / args.reps;
  std::printf(
      "rest, GET /api/v1/tags/{id}/track of one hour (%.1f MB, status %d): median %.2f ms, "
      "p99 %.2f ms, min %.2f ms over %zu requests after %d cold ones (median %.2f ms); server "
      "CPU %.1f ms a warm request (client and server on this machine)\n",
      static_cast<double>(bytes) / 1e6, status, ms.Get(), ms.Percentile(99), ms.Min(), ms.v.size(),
      kCold, cold_ms.Get(), server_cpu_ms);
  std::string tag_list;  // the bench's tags only (the insert section adds others)
  for (int tag = 0; tag < tags; ++tag)
    tag_list += (tag > 0 ? ",agv-" : "agv-") + std::to_string(tag);
  for (const char* format : {"csv", "ndjson", "geojson"}) {
    Median rate;
    std::size_t got = 0;
    for (int rep = 0; rep < std::max(1, args.reps / 3); ++rep) {
      got = 0;
      const Clock::time_point start = Clock::now();
      const httplib::Result res =
          client.Get(std::string("/api/v1/export?format=") + format + "&tags=" + tag_list,
                     httplib::Headers{}, [&](const char* data, std::size_t n) {
                       got += n;
                       (void)data;
                       return true;
                     });
      const double s = Seconds(Clock::now() - start);
      if (!res || res->status != 200) {
        std::printf("rest, export %s failed (status %d)\n", format, res ? res->status : -1);
        break;
      }
      rate.Add(static_cast<double>(args.rows) / s);
    }
    std::printf("rest, GET /api/v1/export?format=%-7s: %.1f MB, median %.0f rows/s end to end\n",
                format, static_cast<double>(got) / 1e6, rate.Get());
  }
}

}  // namespace

int main(int argc, char** argv) {
  Args args;
  if (!ParseArgs(argc, argv, &args)) return 2;
  const int tags = args.tags > 0 ? args.tags : static_cast<int>(std::max(1L, args.rows / kHour));
  const int per_tag = static_cast<int>(args.rows / tags);
  args.rows = static_cast<long>(tags) * per_tag;
  const bool sqlite = args.store.empty() || args.store.rfind("sqlite:", 0) == 0;
  const std::string path = !args.store.empty()
                               ? (sqlite ? args.store.substr(7) : "")
                               : args.dir + "/db_bench_" + std::to_string(getpid()) + ".db";
  if (sqlite) RemoveDb(path);
  std::printf("db_bench: %d tags x %d fixes (10 Hz) = %ld rows, store %s\n", tags, per_tag,
              args.rows, sqlite ? path.c_str() : rtls::db::RedactStoreUri(args.store).c_str());
  {
    rtls::db::StoreOptions options;
    if (args.chunk_fixes > 0) options.sqlite.chunk_fixes = args.chunk_fixes;
    if (sqlite) std::printf("db_bench: chunks of %d fixes\n", options.sqlite.chunk_fixes);
    const std::unique_ptr<rtls::db::TrackStore> opened =
        rtls::db::OpenTrackStore(sqlite ? "sqlite:" + path : args.store, options);
    rtls::db::TrackStore& store = *opened;
    if (args.Want("insert") || args.Want("size")) {
      BenchInsert(store, tags, per_tag, args.batch);
    } else {
      // The other sections need the rows; written as fast as possible, not timed.
      rtls::db::WriteBatch batch;
      for (int i = 0; i < per_tag; ++i) {
        for (int tag = 0; tag < tags; ++tag) {
          batch.fixes.push_back(MakeFix(tag, i));
          if (batch.fixes.size() == 10000) {
            store.Write(batch);
            batch.fixes.clear();
          }
        }
      }
      if (!batch.fixes.empty()) store.Write(batch);
    }
    auto* sqlite_store = dynamic_cast<rtls::db::SqliteTrackStore*>(&store);
    if (args.Want("size") && sqlite_store != nullptr) {
      sqlite_store->Checkpoint();
      const long long bytes = FileBytes(path) + FileBytes(path + "-wal");
      const double fixes = static_cast<double>(store.CountFixes());
      std::printf(
          "size: %lld bytes for %.0f fixes = %.1f MB per million fixes (%.0f bytes a fix)\n", bytes,
          fixes, static_cast<double>(bytes) / fixes, static_cast<double>(bytes) / fixes);
    }
    if (args.Want("query")) BenchQuery(args, store, tags);
    if (args.Want("export")) BenchExport(args, store, tags);
  }
  if (args.Want("rest") && !args.server.empty()) {
    BenchRest(args, sqlite ? "sqlite:" + path : args.store, tags);
  }
  if (!args.keep && sqlite) RemoveDb(path);
  return 0;
}
