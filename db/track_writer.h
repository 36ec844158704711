// The batched writer: the pipeline hands it fixes (TryEnqueue), its own thread writes them to a
// TrackStore in one transaction per batch, retries on errors without dropping rows, and prunes old
// tracks in the background.
//
// Durability contract (CONTRACT.md section 7): a batch TryEnqueue accepted is committed within
// `flush_interval` of its receive time (WriteBatch::recv_t) while the store works (the writer takes
// it when 1/4 of the interval has passed since recv_t, leaving three quarters for the
// transaction; a batch that spent longer than that upstream is written at once); Stop() (and the
// destructor) write everything accepted before returning, giving up only after `stop_timeout` of
// failures (counted in rows_dropped). On errors the rows stay queued and the write is retried with
// a doubling backoff; health() says what failed until a write succeeds again.
#pragma once

#include <chrono>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "core/fix.h"
#include "db/track_store.h"

namespace rtls::db {

struct TrackWriterOptions {
  std::chrono::milliseconds flush_interval{200};  // max age of an accepted row before its commit
  std::size_t batch_rows = 1000;                  // write as soon as this many rows are queued
  std::size_t queue_capacity = 200000;  // rows queued or awaiting retry; TryEnqueue refuses beyond
  double retention_days = 0.0;          // drop fixes with t older than this; 0 keeps everything
  std::chrono::milliseconds retention_interval{60000};  // how often a retention pass runs
  std::int64_t retention_chunk_rows = 2000;  // rows per delete transaction (keeps each one short)
  std::chrono::milliseconds retry_initial{50};    // backoff after a failed write, doubling ...
  std::chrono::milliseconds retry_max{5000};      // ... up to this
  std::chrono::milliseconds stop_timeout{10000};  // Stop() gives up on a failing store after this
  // Called on the writer thread after each committed transaction with its duration, s.
  std::function<void(double)> on_write_seconds;
};

// Counters for /metrics. Latencies are of one batch's Write (transaction included), in ms.
struct TrackWriterStats {
  std::int64_t rows_written = 0;  // rows committed (fixes + tags + items + raw)
  std::int64_t fixes_written = 0;
  std::int64_t batches = 0;       // committed transactions
  std::int64_t errors = 0;        // failed write attempts (each retried)
  std::int64_t rows_refused = 0;  // rows TryEnqueue refused because the queue was full
  std::int64_t rows_dropped = 0;  // rows given up at Stop() after stop_timeout of failures
  std::int64_t retention_deleted = 0;
  std::size_t queue_rows = 0;  // rows accepted and not yet committed
  std::size_t queue_capacity = 0;
  // Age of the oldest row accepted and not yet committed, by its batch's recv_t (steady clock;
  // an age beyond flush_interval counts as flush_interval at acceptance); 0 when none.
  double oldest_row_age_ms = 0.0;
  double last_write_ms = 0.0;
  double avg_write_ms = 0.0;
  double max_write_ms = 0.0;
};

struct StoreHealth {
  bool ok = true;
  std::string
      message;   // the last error while !ok ("sqlite error 13 (database or disk is full) ...")
  int code = 0;  // its DbError code
};

// Thread safety: TryEnqueue, Flush, stats and health may be called from any thread; Stop from one.
class TrackWriter {
 public:
  // Starts the writer thread. `store` must outlive the writer; only this writer may write to it.
  explicit TrackWriter(TrackStore* store, TrackWriterOptions options = {});
  ~TrackWriter();  // Stop()
  TrackWriter(const TrackWriter&) = delete;
  TrackWriter& operator=(const TrackWriter&) = delete;

  // Queues the batch; false (and nothing queued) when it would exceed queue_capacity or after
  // Stop(): the server answers 503 then. A batch larger than the capacity is refused always.
  bool TryEnqueue(WriteBatch batch);
  bool TryEnqueue(std::vector<core::Fix> fixes, double recv_t = 0.0);
  // Blocks until everything accepted before the call is committed or `timeout` passes; true when
  // committed. For tests and for an orderly checkpoint; the thread flushes by itself anyway.
  bool Flush(std::chrono::milliseconds timeout);
  // Writes everything accepted, then ends the thread. Idempotent.
  void Stop();

  TrackWriterStats stats() const;
  StoreHealth health() const;
  const TrackWriterOptions& options() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rtls::db
