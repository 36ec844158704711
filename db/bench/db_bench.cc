// Storage figures on this machine: rows/s written (direct batches and through the TrackWriter),
// one tag's hour of 10 Hz track read back (ms), and the export of every row in each format (rows/s).
// Usage: db_bench [total_rows (default 1000000)] [folder for the temporary file (default /tmp)]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <string>
#include <unistd.h>
#include <vector>

#include "db/export.h"
#include "db/track_store.h"
#include "db/track_writer.h"

namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::duration d) { return std::chrono::duration<double>(d).count(); }

// CPU seconds of the whole process (all threads): the figure that does not depend on what else
// runs on a shared machine, printed beside the wall-clock one.
double CpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

constexpr double kT0 = 1765600000.0;
constexpr double kRate = 10.0;  // Hz per tag
constexpr int kHour = 36000;    // fixes per tag per hour at 10 Hz

rtls::core::Fix MakeFix(int tag, int i) {
  rtls::core::Fix f;
  f.tag = "agv-" + std::to_string(tag);
  f.t = kT0 + i / kRate;
  f.pos = rtls::core::Vec3(10.0 + 0.01 * i + tag, 5.0 + 0.003 * i, 0.6);
  f.cov << 9e-4, 1e-4, 0, 1e-4, 1.1e-3, 0, 0, 0, 0;
  f.zone = (i / 600) % 2 == 0 ? "Z1" : "";
  f.anchors = 5;
  if (i % 10 == 0) f.rejected = {"BS4"};
  f.residual = 0.021;
  f.source = rtls::core::FixSource::kRanges;
  f.filtered = true;
  return f;
}

void RemoveDb(const std::string& path) {
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
}

}  // namespace

int main(int argc, char** argv) {
  const long total = argc > 1 ? std::atol(argv[1]) : 1000000;
  const std::string dir = argc > 2 ? argv[2] : "/tmp";
  const int tags = static_cast<int>(std::max(1L, total / kHour));
  const int per_tag = static_cast<int>(total / tags);
  const std::string path = dir + "/db_bench_" + std::to_string(getpid()) + ".db";
  RemoveDb(path);
  std::printf("db_bench: %d tags x %d fixes (10 Hz) = %ld rows, file %s\n", tags, per_tag,
              static_cast<long>(tags) * per_tag, path.c_str());
  {
    rtls::db::SqliteTrackStore store(path);

    // 1. Direct batches of 1000 rows, interleaved by time as a live feed writes them.
    {
      rtls::db::WriteBatch batch;
      long written = 0;
      const Clock::time_point start = Clock::now();
      const double cpu0 = CpuSeconds();
      for (int i = 0; i < per_tag; ++i) {
        for (int tag = 0; tag < tags; ++tag) {
          batch.fixes.push_back(MakeFix(tag, i));
          if (batch.fixes.size() == 1000) {
            store.Write(batch);
            written += 1000;
            batch.fixes.clear();
          }
        }
      }
      if (!batch.fixes.empty()) {
        written += static_cast<long>(batch.fixes.size());
        store.Write(batch);
      }
      const double s = Seconds(Clock::now() - start);
      const double cpu = CpuSeconds() - cpu0;
      std::printf(
          "write, direct 1000-row transactions: %ld rows in %.2f s = %.0f rows/s (CPU %.2f s = "
          "%.0f rows per CPU-s)\n",
          written, s, static_cast<double>(written) / s, cpu, static_cast<double>(written) / cpu);
    }

    // 2. Through the TrackWriter (its thread, queue and batching), 100 000 more rows, replacing
    // existing (tag, t) in the first hour's range of a fresh tag set.
    {
      rtls::db::TrackWriterOptions options;
      rtls::db::TrackWriter writer(&store, options);
      const int n = 100000;
      const Clock::time_point start = Clock::now();
      const double cpu0 = CpuSeconds();
      std::vector<rtls::core::Fix> fixes;
      for (int i = 0; i < n; ++i) {
        fixes.push_back(MakeFix(1000 + i % 10, i / 10));
        if (fixes.size() == 100) {
          while (!writer.TryEnqueue(std::move(fixes))) writer.Flush(std::chrono::milliseconds(100));
          fixes.clear();
        }
      }
      writer.Flush(std::chrono::seconds(60));
      const double s = Seconds(Clock::now() - start);
      const double cpu = CpuSeconds() - cpu0;
      const rtls::db::TrackWriterStats st = writer.stats();
      std::printf(
          "write, TrackWriter (100-fix enqueues): %d rows in %.2f s = %.0f rows/s (%.0f rows per "
          "CPU-s); %lld batches, write latency avg %.2f ms, max %.2f ms\n",
          n, s, n / s, n / cpu, static_cast<long long>(st.batches), st.avg_write_ms,
          st.max_write_ms);
    }

    // 3. One tag's hour at 10 Hz, read whole (median of 9).
    {
      std::vector<double> ms, cpu_ms;
      std::size_t points = 0;
      for (int rep = 0; rep < 9; ++rep) {
        const Clock::time_point start = Clock::now();
        const double cpu0 = CpuSeconds();
        const rtls::db::TrackPage page =
            store.Track("agv-" + std::to_string(rep % tags), kT0, kT0 + 3600.0, kHour + 10);
        ms.push_back(Seconds(Clock::now() - start) * 1e3);
        cpu_ms.push_back((CpuSeconds() - cpu0) * 1e3);
        points = page.points.size();
      }
      std::sort(ms.begin(), ms.end());
      std::sort(cpu_ms.begin(), cpu_ms.end());
      std::printf(
          "query, one tag's hour (%zu points, as Fix values): median %.2f ms (min %.2f, max %.2f), "
          "CPU median %.2f ms\n",
          points, ms[ms.size() / 2], ms.front(), ms.back(), cpu_ms[cpu_ms.size() / 2]);
      const Clock::time_point start = Clock::now();
      const std::vector<rtls::core::Fix> latest = store.LatestFixes();
      std::printf("query, latest fix of %zu tags: %.2f ms\n", latest.size(),
                  Seconds(Clock::now() - start) * 1e3);
    }

    // 4. Export of the first tag set (total rows), each format, to a sink that counts bytes.
    for (rtls::db::ExportFormat format :
         {rtls::db::ExportFormat::kCsv, rtls::db::ExportFormat::kNdjson,
          rtls::db::ExportFormat::kGeoJson}) {
      rtls::db::ExportRequest request;
      request.format = format;
      for (int tag = 0; tag < tags; ++tag) request.tags.push_back("agv-" + std::to_string(tag));
      std::size_t bytes = 0, chunks = 0;
      const Clock::time_point start = Clock::now();
      const double cpu0 = CpuSeconds();
      const rtls::db::ExportResult result =
          rtls::db::ExportTracks(store, request, [&](std::string_view chunk) {
            bytes += chunk.size();
            ++chunks;
            return true;
          });
      const double s = Seconds(Clock::now() - start);
      const double cpu = CpuSeconds() - cpu0;
      const double rows = static_cast<double>(result.rows);
      std::printf(
          "export %-7s: %lld rows in %.2f s = %.0f rows/s (%.0f rows per CPU-s), %.1f MB in %zu "
          "chunks\n",
          rtls::db::ExportFormatName(format), static_cast<long long>(result.rows), s, rows / s,
          rows / cpu, static_cast<double>(bytes) / 1e6, chunks);
    }
  }
  RemoveDb(path);
  return 0;
}
