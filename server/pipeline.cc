#include "server/pipeline.h"

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <map>
#include <mutex>
#include <set>
#include <thread>
#include <unordered_set>
#include <utility>
#include <variant>

#include "db/wall_clock.h"
#include "server/item_records.h"

namespace rtls::server {
namespace {

using Clock = std::chrono::steady_clock;

constexpr Clock::time_point kNever = Clock::time_point::max();

using core::TagOf;

double TimeOf(const core::Measurement& m) {
  return std::visit([](const auto& v) { return v.t; }, m);
}

const char* TypeOf(const core::Measurement& m) {
  switch (m.index()) {
    case 0:
      return "ranges";
    case 1:
      return "twr";
    case 2:
      return "tdoa";
    default:
      return "position";
  }
}

}  // namespace

struct Pipeline::Impl {
  // One Submit: queued and taken as a whole (one lock and one move a body, not one a report).
  struct Batch {
    std::vector<core::Measurement> measurements;
    double recv = 0.0;
    Clock::time_point origin;      // `recv` on the steady clock: what the queue age counts from
    std::vector<std::string> raw;  // empty unless raw reports are stored
  };

  Impl(core::Site s, core::EngineOptions engine_options, PipelineOptions o, db::TrackWriter* w,
       Metrics* mt)
      : site(std::make_shared<const core::Site>(s)),
        engine_options(engine_options),
        engine(std::make_unique<core::Engine>(std::move(s), engine_options)),
        options(o),
        writer(w),
        metrics(mt),
        max_queue_age(o.max_queue_age ? *o.max_queue_age
                      : w != nullptr  ? w->options().flush_interval / 2
                                      : std::chrono::milliseconds{0}) {}

  // A copy for readers, replaced whole by ReplaceSite (guarded by `site_mu`): the engine's own is
  // only touched by the worker.
  mutable std::mutex site_mu;
  std::shared_ptr<const core::Site> site;
  const core::EngineOptions engine_options;
  std::unique_ptr<core::Engine> engine;  // worker thread only (and ReplaceSite before Start)
  const PipelineOptions options;
  db::TrackWriter* const writer;
  Metrics* const metrics;
  const std::chrono::milliseconds max_queue_age;  // resolved; 0: no limit
  OutputSink sink;
  MeasurementObserver observer;

  // Queue, guarded by `mu`.
  mutable std::mutex mu;
  std::condition_variable cv;
  std::deque<Batch> queue;
  std::size_t queued = 0;  // measurements in `queue`
  // The oldest origin of the slice the worker took and has not handed on yet; kNever: none.
  Clock::time_point busy_origin = kNever;
  std::vector<std::function<void(core::Engine&)>> queries;  // and Resume's tasks
  // Sites waiting to replace the engine's (ReplaceSite), each with the promise its caller waits on.
  std::vector<std::pair<core::Site, std::shared_ptr<std::promise<void>>>> site_changes;
  bool stopping = false;
  bool started = false;
  std::uint64_t submitted = 0;  // measurements queued so far
  std::uint64_t processed = 0;  // measurements pushed and emitted so far
  std::condition_variable processed_cv;
  std::thread worker;

  // Snapshot for the readers, guarded by `snap_mu`; written by the worker only.
  mutable std::mutex snap_mu;
  std::map<std::string, core::Fix> latest;
  std::map<std::string, core::TagKind> kinds;
  double latest_t = 0.0;

  // Worker state.
  std::unordered_set<std::string> kinds_written;  // tags whose kind the db has been given
  // Only the site lists items (unlisted tags are `unknown`): without any, no fix needs its kind.
  bool site_has_items = HasItems(*site);

  static bool HasItems(const core::Site& s) {
    return std::any_of(s.tags.begin(), s.tags.end(),
                       [](const core::TagInfo& t) { return t.kind == core::TagKind::kItem; });
  }

  std::shared_ptr<const core::Site> Site() const {
    std::lock_guard<std::mutex> lock(site_mu);
    return site;
  }

  // Worker (or before Start): the open epochs of the old engine close and their fixes go out, then
  // a new engine on `next` takes over, with the calibration of the anchors that stay (Engine::
  // CarryOver). Tracks, items' estimates and zone statistics start again: they were made with the
  // old anchors.
  void SwapEngine(core::Site next) {
    core::EngineOutput out;
    engine->Flush(&out);
    Emit(&out, {}, 0.0, false);
    auto fresh = std::make_unique<core::Engine>(next, engine_options);
    fresh->CarryOver(*engine);  // the calibration of anchors that did not move
    engine = std::move(fresh);
    site_has_items = HasItems(next);
    std::lock_guard<std::mutex> lock(site_mu);
    site = std::make_shared<const core::Site>(std::move(next));
  }

  void Run() {
    std::vector<Batch> batches;
    std::vector<std::function<void(core::Engine&)>> pending_queries;
    std::vector<std::pair<core::Site, std::shared_ptr<std::promise<void>>>> pending_sites;
    auto last_tick = std::chrono::steady_clock::now();
    while (true) {
      bool stop_now = false;
      std::size_t taken = 0;
      {
        std::unique_lock<std::mutex> lock(mu);
        cv.wait_for(lock, options.tick_interval, [&] {
          return !queue.empty() || !queries.empty() || !site_changes.empty() || stopping;
        });
        // Take a bounded slice (whole batches, about 512 measurements: a few ms of engine work)
        // so that queries and ticks are not starved by a flood.
        batches.clear();
        while (!queue.empty() && (taken == 0 || taken + queue.front().measurements.size() <= 512)) {
          taken += queue.front().measurements.size();
          busy_origin = std::min(busy_origin, queue.front().origin);
          batches.push_back(std::move(queue.front()));
          queue.pop_front();
        }
        queued -= taken;
        pending_queries.swap(queries);
        pending_sites.swap(site_changes);
        stop_now = stopping && queue.empty();
      }
      core::EngineOutput out;
      out.fixes.reserve(taken);
      db::WriteBatch raw_batch;
      // The slice's earliest receive time goes with its fixes, so that the writer flushes them by
      // the reports' age (time in this queue included). Fixes of a tick (TWR epochs whose window
      // passed) carry the tick's time: their reports had to wait for the window anyway.
      double slice_recv = 0.0;
      for (const Batch& b : batches) {
        if (b.recv > 0.0 && (slice_recv == 0.0 || b.recv < slice_recv)) slice_recv = b.recv;
      }
      for (const Batch& b : batches) {
        for (std::size_t i = 0; i < b.measurements.size(); ++i) {
          const core::Measurement& m = b.measurements[i];
          const std::size_t before = out.fixes.size();
          const core::Status status = engine->Push(m, b.recv, &out);
          if (!status.ok()) metrics->engine_refused.fetch_add(1, std::memory_order_relaxed);
          if (observer) {
            observer(m, out.fixes.data() + before, out.fixes.size() - before, b.recv, *engine);
          }
          if (i < b.raw.size() && !b.raw[i].empty()) {
            raw_batch.raw.push_back({b.recv, TagOf(m), TimeOf(m), TypeOf(m), b.raw[i]});
          }
        }
      }
      const auto now_steady = std::chrono::steady_clock::now();
      if (now_steady - last_tick >= options.tick_interval || stop_now) {
        // On stop, close every open TWR epoch: a time beyond any window.
        const double now = stop_now ? db::WallClockNow() + engine->options().twr_window + 3600.0
                                    : db::WallClockNow();
        engine->Tick(now, &out);
        last_tick = now_steady;
      }
      const bool produced = !out.fixes.empty();
      Emit(&out, std::move(raw_batch), slice_recv, stop_now);
      if (produced) {
        const double handed = db::WallClockNow();
        for (const Batch& b : batches) {
          if (b.recv > 0.0) metrics->report_to_fix.Observe(std::max(0.0, handed - b.recv));
        }
      }
      if (taken > 0) {
        std::lock_guard<std::mutex> lock(mu);
        processed += taken;
        busy_origin = kNever;
      }
      processed_cv.notify_all();
      // A site change falls between two slices: every measurement before it met the old site,
      // every one after it the new one.
      for (auto& [next, done] : pending_sites) {
        SwapEngine(std::move(next));
        done->set_value();
      }
      pending_sites.clear();
      for (auto& q : pending_queries) q(*engine);
      pending_queries.clear();
      if (stop_now) break;
    }
    // Site changes and queries that arrived during the last pass still get done (the changes
    // outside `mu`: the flush they start may wait on the writer, which takes it).
    std::unique_lock<std::mutex> lock(mu);
    pending_sites.swap(site_changes);
    lock.unlock();
    for (auto& [next, done] : pending_sites) {
      SwapEngine(std::move(next));
      done->set_value();
    }
    lock.lock();
    for (auto& q : queries) q(*engine);
    queries.clear();
  }

  // `recv`: the receive time the fixes are aged by in the writer (0: now).
  void Emit(core::EngineOutput* out, db::WriteBatch batch, double recv, bool stopping_now) {
    if (out->fixes.empty() && out->events.empty() && batch.raw.empty()) return;
    metrics->fixes.fetch_add(static_cast<std::int64_t>(out->fixes.size()),
                             std::memory_order_relaxed);
    metrics->zone_events.fetch_add(static_cast<std::int64_t>(out->events.size()),
                                   std::memory_order_relaxed);
    for (const core::ProximityEvent& p : out->proximity) {
      if (p.phase == core::ProximityPhase::kStart) {
        metrics->proximity_starts.fetch_add(1, std::memory_order_relaxed);
      } else if (p.phase == core::ProximityPhase::kEnd) {
        metrics->proximity_ends.fetch_add(1, std::memory_order_relaxed);
      }
    }
    {
      std::lock_guard<std::mutex> lock(snap_mu);
      for (const core::Fix& f : out->fixes) {
        const auto [it, inserted] = latest.try_emplace(f.tag);
        if (inserted || it->second.t <= f.t) it->second = f;
        latest_t = std::max(latest_t, f.t);
        if (inserted) kinds.try_emplace(f.tag, engine->KindOf(f.tag));
      }
    }
    // The live sink first, then the fixes move (not copy) into the writer's batch.
    if (sink) sink(*out);
    if (writer != nullptr) {
      for (const core::Fix& f : out->fixes) {
        const bool new_tag = kinds_written.insert(f.tag).second;
        const core::TagKind kind =
            new_tag || site_has_items ? engine->KindOf(f.tag) : core::TagKind::kUnknown;
        if (new_tag) {
          db::TagRecord rec;
          rec.id = f.tag;
          rec.kind = core::TagKindName(kind);
          batch.tags.push_back(std::move(rec));
        }
        if (kind == core::TagKind::kItem) {
          if (const auto item = engine->Item(f.tag)) {
            batch.items.push_back(ItemRecordOf(f.tag, *item, f.t));
          }
        }
      }
      batch.fixes = std::move(out->fixes);
      batch.recv_t = recv > 0.0 ? recv : db::WallClockNow();
      if (batch.rows() > 0) Hand(std::move(batch), stopping_now);
    }
  }

  // The oldest origin not yet handed on; kNever when idle. Under `mu`. Batches are queued nearly in
  // receive order (concurrent submitters differ by their decode time), so the front stands for
  // the queue.
  Clock::time_point OldestOrigin() const {
    return std::min(queue.empty() ? kNever : queue.front().origin, busy_origin);
  }

  // Hands a batch to the writer, waiting while its queue is full: the engine queue then fills
  // and ingest answers 503, which is the backpressure chain (never a silent drop).
  void Hand(db::WriteBatch batch, bool stopping_now) {
    const auto deadline = std::chrono::steady_clock::now() + options.stop_timeout;
    while (!writer->TryEnqueue(batch)) {
      metrics->writer_retries.fetch_add(1, std::memory_order_relaxed);
      bool give_up = false;
      {
        std::lock_guard<std::mutex> lock(mu);
        give_up = (stopping || stopping_now) && std::chrono::steady_clock::now() > deadline;
      }
      if (give_up) {
        std::fprintf(stderr, "rtls-server: db writer stayed full at stop; %zu rows not stored\n",
                     batch.rows());
        return;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }
};

Pipeline::Pipeline(core::Site site, core::EngineOptions engine_options, PipelineOptions options,
                   db::TrackWriter* writer, Metrics* metrics)
    : impl_(std::make_unique<Impl>(std::move(site), engine_options, options, writer, metrics)) {}

Pipeline::~Pipeline() { Stop(); }

void Pipeline::Restore(const std::vector<core::Fix>& latest,
                       const std::vector<db::TagRecord>& tags) {
  std::lock_guard<std::mutex> lock(impl_->snap_mu);
  for (const db::TagRecord& t : tags) {
    impl_->kinds[t.id] = core::TagKindFromName(t.kind).value_or(core::TagKind::kUnknown);
    impl_->kinds_written.insert(t.id);
  }
  for (const core::Fix& f : latest) {
    impl_->latest[f.tag] = f;
    impl_->latest_t = std::max(impl_->latest_t, f.t);
    if (impl_->kinds.find(f.tag) == impl_->kinds.end()) {
      impl_->kinds[f.tag] = core::TagKind::kUnknown;
    }
  }
}

int Pipeline::RestoreCalibration(const std::vector<core::SavedAnchorCalibration>& saved) {
  return impl_->engine->RestoreCalibration(saved);
}

void Pipeline::SetOutputSink(OutputSink sink) { impl_->sink = std::move(sink); }

void Pipeline::Observe(const core::EngineOutput& output) {
  {
    std::lock_guard<std::mutex> lock(impl_->snap_mu);
    for (const core::Fix& f : output.fixes) {
      const auto [it, inserted] = impl_->latest.try_emplace(f.tag);
      if (inserted || it->second.t <= f.t) it->second = f;
      impl_->latest_t = std::max(impl_->latest_t, f.t);
      if (inserted) {
        // The site's kind (the engine that knows an item's state is on another node).
        core::TagKind kind = core::TagKind::kUnknown;
        if (const core::TagInfo* info = impl_->Site()->FindTag(f.tag)) kind = info->kind;
        impl_->kinds.try_emplace(f.tag, kind);
      }
    }
  }
  if (impl_->sink) impl_->sink(output);
}
void Pipeline::SetMeasurementObserver(MeasurementObserver observer) {
  impl_->observer = std::move(observer);
}

void Pipeline::Start() {
  std::lock_guard<std::mutex> lock(impl_->mu);
  if (impl_->started) return;
  impl_->started = true;
  impl_->worker = std::thread([this] { impl_->Run(); });
}

void Pipeline::Stop() {
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    if (impl_->stopping && !impl_->worker.joinable()) return;
    impl_->stopping = true;
  }
  impl_->cv.notify_all();
  if (impl_->worker.joinable()) impl_->worker.join();
}

SubmitResult Pipeline::Submit(std::vector<core::Measurement> batch, double recv_time,
                              std::vector<std::string> raw) {
  if (impl_->writer != nullptr) {
    const db::StoreHealth health = impl_->writer->health();
    const db::TrackWriterStats stats = impl_->writer->stats();
    // Room for at least this batch's fixes (about one per report) in the db queue, and a writer
    // within its flush interval (rows older than that are late already: more would be later).
    const double flush_ms =
        std::chrono::duration<double, std::milli>(impl_->writer->options().flush_interval).count();
    if (!health.ok || stats.queue_rows + batch.size() > stats.queue_capacity ||
        stats.oldest_row_age_ms > flush_ms) {
      return SubmitResult::kStoreFull;
    }
  }
  // The batch's receive time on the steady clock (a wall clock step cannot age the queue). A
  // batch older than the budget at submission (a slow decode, a skewed clock) counts as exactly
  // at it: admitted, but the next one waits until it is handed on.
  // Without a budget the age is only shown, and a bogus receive time shows as at most 1 s.
  const std::chrono::milliseconds budget = impl_->max_queue_age;
  const double max_lag_s = budget.count() > 0 ? std::chrono::duration<double>(budget).count() : 1.0;
  const double lag_s = std::clamp(db::WallClockNow() - recv_time, 0.0, max_lag_s);
  const Clock::time_point now = Clock::now();
  const Clock::time_point origin =
      now - std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(lag_s));
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    if (impl_->stopping || !impl_->started) return SubmitResult::kStopped;
    if (impl_->queued + batch.size() > impl_->options.queue_capacity) {
      return SubmitResult::kQueueFull;
    }
    const Clock::time_point oldest = impl_->OldestOrigin();
    if (budget.count() > 0 && oldest != kNever && now - oldest >= budget) {
      return SubmitResult::kQueueLate;
    }
    const std::size_t n = batch.size();
    impl_->queue.push_back(Impl::Batch{std::move(batch), recv_time, origin, std::move(raw)});
    impl_->queued += n;
    impl_->submitted += n;
  }
  impl_->cv.notify_one();
  return SubmitResult::kQueued;
}

bool Pipeline::Post(std::function<void(core::Engine&)> task) {
  {
    std::lock_guard<std::mutex> lock(impl_->mu);
    if (!impl_->started || !impl_->worker.joinable()) return false;
    impl_->queries.push_back(std::move(task));
  }
  impl_->cv.notify_one();
  return true;
}

bool Pipeline::Resume(std::vector<core::Fix> latest, std::chrono::milliseconds timeout) {
  auto done = std::make_shared<std::promise<void>>();
  std::future<void> finished = done->get_future();
  auto fixes = std::make_shared<std::vector<core::Fix>>(std::move(latest));
  Impl* impl = impl_.get();  // the task runs on the worker, which the pipeline outlives
  const bool posted = Post([fixes, done, impl](core::Engine& engine) {
    for (const core::Fix& f : *fixes) engine.Resume(f);
    {
      std::lock_guard<std::mutex> lock(impl->snap_mu);
      for (const core::Fix& f : *fixes) {
        const auto [it, inserted] = impl->latest.try_emplace(f.tag, f);
        if (!inserted && it->second.t < f.t) it->second = f;
        impl->latest_t = std::max(impl->latest_t, f.t);
        if (inserted) impl->kinds.try_emplace(f.tag, engine.KindOf(f.tag));
      }
    }
    done->set_value();
  });
  return posted && finished.wait_for(timeout) == std::future_status::ready;
}

std::vector<core::Fix> Pipeline::LatestFixes() const {
  std::lock_guard<std::mutex> lock(impl_->snap_mu);
  std::vector<core::Fix> out;
  out.reserve(impl_->latest.size());
  for (const auto& [tag, fix] : impl_->latest) out.push_back(fix);
  return out;
}

std::optional<core::Fix> Pipeline::LatestFix(const std::string& tag) const {
  std::lock_guard<std::mutex> lock(impl_->snap_mu);
  const auto it = impl_->latest.find(tag);
  if (it == impl_->latest.end()) return std::nullopt;
  return it->second;
}

std::vector<TagSummary> Pipeline::Tags() const {
  std::map<std::string, TagSummary> by_id;
  const std::shared_ptr<const core::Site> site = impl_->Site();
  for (const core::TagInfo& t : site->tags) by_id[t.id] = TagSummary{t.id, t.kind, {}};
  std::lock_guard<std::mutex> lock(impl_->snap_mu);
  for (const auto& [id, kind] : impl_->kinds) {
    auto it = by_id.find(id);
    if (it == by_id.end()) by_id[id] = TagSummary{id, kind, {}};
  }
  for (const auto& [id, fix] : impl_->latest) by_id[id].last = fix;
  std::vector<TagSummary> out;
  out.reserve(by_id.size());
  for (auto& [id, summary] : by_id) {
    summary.id = id;
    out.push_back(std::move(summary));
  }
  return out;
}

std::optional<TagSummary> Pipeline::Tag(const std::string& id) const {
  TagSummary summary;
  summary.id = id;
  bool known = false;
  const std::shared_ptr<const core::Site> site = impl_->Site();
  if (const core::TagInfo* info = site->FindTag(id)) {
    summary.kind = info->kind;
    known = true;
  }
  std::lock_guard<std::mutex> lock(impl_->snap_mu);
  if (!known) {
    const auto it = impl_->kinds.find(id);
    if (it != impl_->kinds.end()) {
      summary.kind = it->second;
      known = true;
    }
  }
  const auto it = impl_->latest.find(id);
  if (it != impl_->latest.end()) {
    summary.last = it->second;
    known = true;
  }
  if (!known) return std::nullopt;
  return summary;
}

double Pipeline::LatestTime() const {
  std::lock_guard<std::mutex> lock(impl_->snap_mu);
  return impl_->latest_t;
}

bool Pipeline::WaitProcessed(std::chrono::milliseconds timeout) {
  std::unique_lock<std::mutex> lock(impl_->mu);
  const std::uint64_t target = impl_->submitted;
  return impl_->processed_cv.wait_for(lock, timeout, [&] { return impl_->processed >= target; });
}

std::size_t Pipeline::queue_depth() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->queued;
}

std::size_t Pipeline::queue_capacity() const { return impl_->options.queue_capacity; }

double Pipeline::queue_age_seconds() const {
  const Clock::time_point now = Clock::now();
  std::lock_guard<std::mutex> lock(impl_->mu);
  const Clock::time_point oldest = impl_->OldestOrigin();
  if (oldest == kNever) return 0.0;
  return std::max(0.0, std::chrono::duration<double>(now - oldest).count());
}

std::chrono::milliseconds Pipeline::max_queue_age() const { return impl_->max_queue_age; }

std::shared_ptr<const core::Site> Pipeline::site() const { return impl_->Site(); }

bool Pipeline::ReplaceSite(core::Site site, std::chrono::milliseconds timeout) {
  auto done = std::make_shared<std::promise<void>>();
  std::future<void> applied = done->get_future();
  {
    std::unique_lock<std::mutex> lock(impl_->mu);
    if (impl_->stopping) return false;
    if (!impl_->started) {
      lock.unlock();
      impl_->SwapEngine(std::move(site));
      return true;
    }
    impl_->site_changes.emplace_back(std::move(site), std::move(done));
  }
  impl_->cv.notify_one();
  return applied.wait_for(timeout) == std::future_status::ready;
}

}  // namespace rtls::server
