#include "db/track_writer.h"

#include <algorithm>
#include <condition_variable>
#include <deque>
#include <exception>
#include <mutex>
#include <thread>
#include <utility>

#include "db/wall_clock.h"

namespace rtls::db {
namespace {

using Clock = std::chrono::steady_clock;

double Ms(Clock::duration d) { return std::chrono::duration<double, std::milli>(d).count(); }

struct Pending {
  WriteBatch batch;
  Clock::time_point accepted;
  std::uint64_t seq = 0;
};

}  // namespace

struct TrackWriter::Impl {
  Impl(TrackStore* s, TrackWriterOptions o) : store(s), options(o) {
    options.batch_rows = std::max<std::size_t>(options.batch_rows, 1);
    options.retention_chunk_rows = std::max<std::int64_t>(options.retention_chunk_rows, 1);
    stats.queue_capacity = options.queue_capacity;
  }

  void Run();
  // Writes `inflight` (already taken off the queue); false on failure (the rows stay in
  // `inflight`). Called without the lock.
  bool WriteInflight();
  void RecordError(const DbError& e);

  TrackStore* store;
  TrackWriterOptions options;

  mutable std::mutex mu;
  std::condition_variable wake;      // the writer thread waits on it
  std::condition_variable progress;  // Flush() waits on it
  std::deque<Pending> queue;
  // The oldest `accepted` in `queue` and in `inflight` (max: none). Rows are aged by their receive
  // time, which need not grow along the queue, so the front is not always the oldest.
  Clock::time_point oldest_waiting = Clock::time_point::max();
  Clock::time_point oldest_inflight = Clock::time_point::max();
  std::size_t queued_rows = 0;      // rows in `queue` and `inflight`: what capacity limits
  std::size_t waiting_rows = 0;     // rows in `queue` only
  std::uint64_t accepted_seq = 0;   // seq of the last accepted batch
  std::uint64_t committed_seq = 0;  // every batch up to this one is committed (or dropped)
  bool flush_requested = false;
  bool stopping = false;
  bool stopped = false;
  TrackWriterStats stats;
  StoreHealth health;
  double total_write_ms = 0.0;

  // Owned by the writer thread.
  std::vector<Pending> inflight;
  std::thread thread;
};

bool TrackWriter::Impl::WriteInflight() {
  std::vector<WriteBatch> batches;  // contiguous for Write; moved back below if it fails
  batches.reserve(inflight.size());
  std::size_t rows = 0, fixes = 0;
  for (Pending& p : inflight) {
    rows += p.batch.rows();
    fixes += p.batch.fixes.size();
    batches.push_back(std::move(p.batch));
  }
  const Clock::time_point start = Clock::now();
  bool ok = true;
  try {
    store->Write(batches.data(), batches.size());
  } catch (const DbError& e) {
    RecordError(e);
    ok = false;
  } catch (const std::exception& e) {  // e.g. bad_alloc: must not end the thread
    RecordError(DbError(0, e.what()));
    ok = false;
  }
  const double ms = Ms(Clock::now() - start);
  if (ok && options.on_write_seconds) options.on_write_seconds(ms / 1000.0);
  if (!ok) {
    for (std::size_t i = 0; i < inflight.size(); ++i) inflight[i].batch = std::move(batches[i]);
    return false;
  }
  std::lock_guard<std::mutex> lock(mu);
  queued_rows -= rows;
  committed_seq = inflight.back().seq;
  stats.rows_written += static_cast<std::int64_t>(rows);
  stats.fixes_written += static_cast<std::int64_t>(fixes);
  stats.batches += 1;
  stats.last_write_ms = ms;
  stats.max_write_ms = std::max(stats.max_write_ms, ms);
  total_write_ms += ms;
  stats.avg_write_ms = total_write_ms / static_cast<double>(stats.batches);
  health = StoreHealth{};
  inflight.clear();
  oldest_inflight = Clock::time_point::max();
  progress.notify_all();
  return true;
}

void TrackWriter::Impl::RecordError(const DbError& e) {
  std::lock_guard<std::mutex> lock(mu);
  stats.errors += 1;
  health.ok = false;
  health.message = e.what();
  health.code = e.code();
}

void TrackWriter::Impl::Run() {
  const auto retention_on = options.retention_days > 0.0;
  Clock::time_point next_retention = Clock::now();  // a first pass right after start
  bool retention_active = false;                    // a pass is under way, chunk by chunk
  std::chrono::milliseconds backoff{0};
  Clock::time_point retry_at{};
  Clock::time_point stop_deadline = Clock::time_point::max();

  // A batch is taken when a quarter of the interval has passed, leaving three quarters for its
  // write, so that it is committed within flush_interval of its receipt while writes take less
  // than 3/4 of it: a write that meets a WAL checkpoint (two fsyncs) can take 100-300 ms on this
  // VM. (Taken at 3/4, such a write made rows late and ingest answer 503 at 20 000 fixes/s.)
  const auto due_age = options.flush_interval / 4;

  std::unique_lock<std::mutex> lock(mu);
  for (;;) {
    const Clock::time_point now = Clock::now();
    if (stopping && stop_deadline == Clock::time_point::max()) {
      stop_deadline = now + options.stop_timeout;
    }
    // Take the queue when a flush is due: by count, by the oldest row's age, on request, at stop,
    // or at once when retrying (the failed rows' deadline has passed already).
    const bool retrying = !inflight.empty();
    const bool due =
        !queue.empty() && (stopping || flush_requested || waiting_rows >= options.batch_rows ||
                           now - oldest_waiting >= due_age || retrying);
    if (retrying && now < retry_at && !(stopping && now >= stop_deadline)) {
      // Back off: wait for the retry time (new rows join the retry then).
      wake.wait_until(lock, std::min(retry_at, stop_deadline));
      continue;
    }
    if (due) {
      // Bound one transaction so a long backlog does not become one huge commit.
      const std::size_t max_rows = options.batch_rows * 16;
      std::size_t taken = 0;
      for (const Pending& p : inflight) taken += p.batch.rows();
      while (!queue.empty() && (taken < max_rows || inflight.empty())) {
        taken += queue.front().batch.rows();
        waiting_rows -= queue.front().batch.rows();
        oldest_inflight = std::min(oldest_inflight, queue.front().accepted);
        inflight.push_back(std::move(queue.front()));
        queue.pop_front();
      }
      oldest_waiting = Clock::time_point::max();
      for (const Pending& p : queue) oldest_waiting = std::min(oldest_waiting, p.accepted);
      if (queue.empty()) flush_requested = false;
    }
    if (!inflight.empty()) {
      lock.unlock();
      const bool ok = WriteInflight();
      lock.lock();
      if (ok) {
        backoff = std::chrono::milliseconds{0};
        continue;
      }
      if (stopping && Clock::now() >= stop_deadline) {
        // The store kept failing through the whole stop_timeout: give up, and say so in stats.
        std::size_t lost = 0;
        for (const Pending& p : inflight) lost += p.batch.rows();
        for (const Pending& p : queue) lost += p.batch.rows();
        stats.rows_dropped += static_cast<std::int64_t>(lost);
        committed_seq = accepted_seq;
        queued_rows = waiting_rows = 0;
        inflight.clear();
        queue.clear();
        oldest_waiting = oldest_inflight = Clock::time_point::max();
        progress.notify_all();
        break;
      }
      backoff =
          backoff.count() == 0 ? options.retry_initial : std::min(backoff * 2, options.retry_max);
      retry_at = Clock::now() + backoff;
      continue;
    }
    if (stopping && queue.empty()) break;
    if (retention_on && (retention_active || Clock::now() >= next_retention)) {
      // One small delete per loop turn, so writes due meanwhile go first.
      const double cutoff = db::WallClockNow() - options.retention_days * 86400.0;
      lock.unlock();
      std::int64_t deleted = 0;
      bool failed = false;
      try {
        deleted = store->DeleteOlderThan(cutoff, options.retention_chunk_rows);
      } catch (const DbError& e) {
        RecordError(e);
        failed = true;
      } catch (const std::exception& e) {
        RecordError(DbError(0, e.what()));
        failed = true;
      }
      lock.lock();
      stats.retention_deleted += deleted;
      retention_active = !failed && deleted >= options.retention_chunk_rows;
      if (!retention_active) next_retention = Clock::now() + options.retention_interval;
      continue;
    }
    // Sleep until the oldest queued row is due, the next retention pass, or a wake-up.
    Clock::time_point until = Clock::time_point::max();
    if (!queue.empty()) until = oldest_waiting + due_age;
    if (retention_on) until = std::min(until, next_retention);
    if (until == Clock::time_point::max()) {
      wake.wait(lock);
    } else {
      wake.wait_until(lock, until);
    }
  }
  stopped = true;
  progress.notify_all();
}

TrackWriter::TrackWriter(TrackStore* store, TrackWriterOptions options)
    : impl_(std::make_unique<Impl>(store, options)) {
  impl_->thread = std::thread([this] { impl_->Run(); });
}

TrackWriter::~TrackWriter() { Stop(); }

bool TrackWriter::TryEnqueue(WriteBatch batch) {
  Impl& im = *impl_;
  const std::size_t rows = batch.rows();
  const double wall_now = db::WallClockNow();
  if (batch.recv_t == 0.0) batch.recv_t = wall_now;  // the time it was accepted
  // Aged by its receive time: the time it spent upstream (the engine queue) counts against its
  // flush interval. Clamped, so a batch from a skewed or replayed clock is merely due at once.
  const auto upstream = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(
      std::clamp(wall_now - batch.recv_t, 0.0,
                 std::chrono::duration<double>(im.options.flush_interval).count())));
  const Clock::time_point accepted = Clock::now() - upstream;
  bool wake = false;
  {
    std::lock_guard<std::mutex> lock(im.mu);
    if (im.stopping || im.queued_rows + rows > im.options.queue_capacity) {
      im.stats.rows_refused += static_cast<std::int64_t>(rows);
      return false;
    }
    if (rows == 0) return true;
    const bool earlier = accepted < im.oldest_waiting;
    im.oldest_waiting = std::min(im.oldest_waiting, accepted);
    im.queue.push_back(Pending{std::move(batch), accepted, ++im.accepted_seq});
    im.queued_rows += rows;
    im.waiting_rows += rows;
    // The thread sleeps until the oldest row is due; it needs a nudge only for an earlier deadline
    // (an empty queue, or a batch older than any queued) or a full batch.
    wake = earlier || im.waiting_rows >= im.options.batch_rows;
  }
  if (wake) im.wake.notify_one();
  return true;
}

bool TrackWriter::TryEnqueue(std::vector<core::Fix> fixes, double recv_t) {
  WriteBatch batch;
  batch.fixes = std::move(fixes);
  batch.recv_t = recv_t;
  return TryEnqueue(std::move(batch));
}

bool TrackWriter::Flush(std::chrono::milliseconds timeout) {
  Impl& im = *impl_;
  std::unique_lock<std::mutex> lock(im.mu);
  const std::uint64_t target = im.accepted_seq;
  if (im.committed_seq >= target) return true;
  im.flush_requested = true;
  im.wake.notify_one();
  return im.progress.wait_for(lock, timeout, [&] {
    return im.committed_seq >= target || im.stopped;
  }) && im.committed_seq >= target;
}

void TrackWriter::Stop() {
  Impl& im = *impl_;
  {
    std::lock_guard<std::mutex> lock(im.mu);
    im.stopping = true;
  }
  im.wake.notify_one();
  if (im.thread.joinable()) im.thread.join();
}

TrackWriterStats TrackWriter::stats() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  TrackWriterStats s = impl_->stats;
  s.queue_rows = impl_->queued_rows;
  const Clock::time_point oldest = std::min(impl_->oldest_waiting, impl_->oldest_inflight);
  if (oldest != Clock::time_point::max()) {
    s.oldest_row_age_ms = std::max(0.0, Ms(Clock::now() - oldest));
  }
  return s;
}

StoreHealth TrackWriter::health() const {
  std::lock_guard<std::mutex> lock(impl_->mu);
  return impl_->health;
}

const TrackWriterOptions& TrackWriter::options() const { return impl_->options; }

}  // namespace rtls::db
