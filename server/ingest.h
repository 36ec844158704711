// One ingest body (an HTTP POST or a /ws/ingest frame) -> decoded reports -> the pipeline, and the
// reply: 202 {"accepted","rejected"}, 400/413 {"error","code"}, or 503
// {"error","code":"overloaded", "retry_after_s"} when the pipeline has no room or is behind (the
// whole body is refused then, so a client retries it as a whole; HTTP also sends Retry-After). The
// one measurement sink of every ingest source. Thread safe (runs on the connection threads).
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>

#include "server/codec.h"
#include "server/metrics.h"
#include "server/pipeline.h"

namespace rtls::server {

struct IngestReply {
  int status = 202;
  std::string body;       // JSON
  int retry_after_s = 0;  // > 0 with 503
};

class Ingestor {
 public:
  // `pipeline` and `metrics` must outlive the ingestor. `context.site` non-null: each body is
  // checked against the pipeline's site at the time (Pipeline::site, which PUT /api/v1/site may
  // replace), not against the one given; null: shape only.
  Ingestor(Pipeline* pipeline, Metrics* metrics, DecodeContext context)
      : pipeline_(pipeline), metrics_(metrics), context_(context) {}

  IngestReply Handle(std::string_view body, bool ndjson) const;
  // Where accepted `anchor_ranges` reports go (the anchors' store); without one they are rejected.
  // Set before the ingest doors open.
  using AnchorRangeSink =
      std::function<core::Status(const std::vector<core::AnchorRangeReport>&, double recv)>;
  void SetAnchorRangeSink(AnchorRangeSink sink) { anchor_sink_ = std::move(sink); }
  // With a bus (--bus): accepted measurements go to `forward` (with each report's JSON text, so
  // DecodeContext::keep_raw must be set) instead of the pipeline, and the reply waits for it; an
  // error answers 503 with its reason. Set before the ingest doors open.
  using Forwarder = std::function<core::Status(const std::vector<core::Measurement>&,
                                               const std::vector<std::string>& raw, double recv)>;
  void SetForwarder(Forwarder forward) { forward_ = std::move(forward); }
  const DecodeContext& context() const { return context_; }
  // Bodies answered 503 for `why` (a SubmitResult other than kQueued), for /metrics.
  std::int64_t refused(SubmitResult why) const {
    return refused_[static_cast<std::size_t>(why)].load(std::memory_order_relaxed);
  }

 private:
  Pipeline* pipeline_;
  Metrics* metrics_;
  DecodeContext context_;
  AnchorRangeSink anchor_sink_;
  Forwarder forward_;
  mutable std::array<std::atomic<std::int64_t>, 5> refused_{};  // by SubmitResult
};

}  // namespace rtls::server
