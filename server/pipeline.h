// The ingest pipeline: decoded measurements from any source (HTTP, WebSocket, the simulator) go
// through one bounded queue to one Engine worker thread; its fixes go to the db TrackWriter, to the
// live sink (the WebSocket hub) and to the latest-fix snapshot that the REST reads use.
//
// Backpressure, never silent loss: Submit refuses a whole batch (the server answers 503) when the
// engine queue or the db queue has no room, or is behind: the oldest batch the engine has not
// handed on was received more than `max_queue_age` ago, or the writer's oldest uncommitted row more
// than its flush interval ago (CONTRACT.md section 7: a fix is in the file within the flush
// interval of its report's receipt, so ingest beyond what the engine and the writer keep up with
// is refused rather than accepted and late). Once Submit returned kQueued the batch is processed,
// and Stop() drains the queue and hands every fix to the writer before returning.
//
// Thread safety: every public method may be called from any thread, except Start/Stop (one owner).
#pragma once

#include <chrono>
#include <cstddef>
#include <functional>
#include <future>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/engine.h"
#include "core/fix.h"
#include "core/measurement.h"
#include "core/site.h"
#include "db/track_store.h"
#include "db/track_writer.h"
#include "server/metrics.h"

namespace rtls::server {

struct PipelineOptions {
  std::size_t queue_capacity =
      20000;  // measurements waiting for the engine (settings use this default)
  // Admission by age: Submit answers kQueueLate while the oldest batch not yet handed to the writer
  // was received this long ago or longer. Unset: half the writer's flush_interval (the engine's
  // share; the writer has the other half), no limit without a writer. 0: no limit.
  std::optional<std::chrono::milliseconds> max_queue_age;
  std::chrono::milliseconds tick_interval{20};  // Engine::Tick period
  // Stop() gives up handing fixes to a writer that stays full after this (counted, logged).
  std::chrono::milliseconds stop_timeout{15000};
};

enum class SubmitResult {
  kQueued,     // every measurement of the batch will be processed
  kQueueFull,  // the engine queue has no room for the batch: 503
  kQueueLate,  // the engine is behind by more than max_queue_age: 503
  kStoreFull,  // the db queue is full or behind its flush interval, or the store fails: 503
  kStopped,    // the pipeline is stopping: 503
};

struct TagSummary {
  std::string id;
  core::TagKind kind = core::TagKind::kUnknown;
  std::optional<core::Fix> last;
};

class Pipeline {
 public:
  // Called on the worker thread with every batch of output (keep it short: it holds the worker).
  using OutputSink = std::function<void(const core::EngineOutput& output)>;

  // `writer` (may be null: no storage) and `metrics` must outlive the pipeline.
  Pipeline(core::Site site, core::EngineOptions engine_options, PipelineOptions options,
           db::TrackWriter* writer, Metrics* metrics);
  ~Pipeline();  // Stop()
  Pipeline(const Pipeline&) = delete;
  Pipeline& operator=(const Pipeline&) = delete;

  // Seeds the latest-fix snapshot (restart: the store's latest fixes and tag kinds). Before Start.
  void Restore(const std::vector<core::Fix>& latest, const std::vector<db::TagRecord>& tags);
  // The engine's online calibration as a previous run saved it (core::Engine::RestoreCalibration):
  // the number of anchors restored. Before Start.
  int RestoreCalibration(const std::vector<core::SavedAnchorCalibration>& saved);
  // Set before Start.
  void SetOutputSink(OutputSink sink);
  // Fixes and zone events another node's engine produced (--bus, the api role's live feed): into
  // the latest-fix snapshot and the output sink as the engine's own would go; never to the engine
  // or the writer. From one thread at a time (the bus subscription's), after Start.
  void Observe(const core::EngineOutput& output);
  // Called on the worker thread after each Engine::Push with the measurement, the fixes that push
  // produced, the batch's receive time and the engine (the anchors' health, which judges ranges
  // as the engine's calibration corrected them). Set before Start; keep it short.
  using MeasurementObserver =
      std::function<void(const core::Measurement& m, const core::Fix* fixes, std::size_t n,
                         double recv, const core::Engine& engine)>;
  void SetMeasurementObserver(MeasurementObserver observer);
  void Start();
  // Refuses new batches, processes every queued one, closes open TWR epochs, hands all fixes to
  // the writer (the caller then stops the writer to commit them). Idempotent.
  void Stop();

  // Queues the batch (all or nothing). `recv_time` is the receive clock, s since the UNIX epoch.
  // `raw` (optional, same length as `batch`) is each report's JSON text for store_raw_reports.
  SubmitResult Submit(std::vector<core::Measurement> batch, double recv_time,
                      std::vector<std::string> raw = {});

  // Latest fix of every tag (ordered by tag), of one tag, and every tag listed or seen.
  std::vector<core::Fix> LatestFixes() const;
  std::optional<core::Fix> LatestFix(const std::string& tag) const;
  std::vector<TagSummary> Tags() const;
  std::optional<TagSummary> Tag(const std::string& id) const;
  // The latest measurement time among the fixes (the zones' "now" for live statistics); 0: none.
  double LatestTime() const;

  // Runs `fn` on the worker thread with the engine, between measurements, and returns its value;
  // nullopt when the worker did not get to it within `timeout` or is stopped. `fn` may outlive the
  // call (after a timeout), so it must own what it captures (capture by value).
  template <typename R>
  std::optional<R> Query(std::function<R(const core::Engine&)> fn,
                         std::chrono::milliseconds timeout) {
    auto task = std::make_shared<std::packaged_task<R(const core::Engine&)>>(std::move(fn));
    std::future<R> result = task->get_future();
    if (!Post([task](const core::Engine& engine) { (*task)(engine); })) return std::nullopt;
    if (result.wait_for(timeout) != std::future_status::ready) return std::nullopt;
    return result.get();
  }

  // --bus, a shard taken over: each tag's latest stored fix into the engine (Engine::Resume, its
  // track restarts there) between two slices of measurements, and into the latest-fix snapshot
  // where it is newer. Blocks until done; false when the pipeline is stopping or the worker did
  // not get to it within `timeout` (it still will).
  bool Resume(std::vector<core::Fix> latest, std::chrono::milliseconds timeout);

  // Blocks until every measurement submitted before the call has been pushed to the engine and its
  // fixes handed on (to the writer and the sink), or `timeout` passes; true when done.
  bool WaitProcessed(std::chrono::milliseconds timeout);

  std::size_t queue_depth() const;
  std::size_t queue_capacity() const;
  // Age of the oldest batch submitted and not yet handed on (queued, or the engine's current
  // slice), by its receive time, in seconds; 0 when none. What max_queue_age limits.
  double queue_age_seconds() const;
  std::chrono::milliseconds max_queue_age() const;  // as resolved; 0: no limit
  // The site the engine runs on now: a snapshot, replaced whole by ReplaceSite (hold the pointer
  // for as long as its contents are used).
  std::shared_ptr<const core::Site> site() const;
  // Replaces the engine's site between two slices of measurements: the old engine's open epochs
  // close and their fixes go out, then a new engine on `site` (validated by the caller) takes over;
  // tracks, items' estimates and zone statistics start again. Blocks until done; false when the
  // pipeline is stopping or the worker did not get to it within `timeout` (it still will).
  bool ReplaceSite(core::Site site, std::chrono::milliseconds timeout);

 private:
  bool Post(std::function<void(core::Engine&)> task);

  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rtls::server
