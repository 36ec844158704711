#include "server/ingest.h"

#include <memory>
#include <utility>

#include "db/wall_clock.h"
#include "server/wire.h"

namespace rtls::server {
IngestReply Ingestor::Handle(std::string_view body, bool ndjson) const {
  const double recv = db::WallClockNow();
  metrics_->ingest_bodies.fetch_add(1, std::memory_order_relaxed);
  // Checked against the site the engine runs on now (PUT /api/v1/site may replace it).
  const std::shared_ptr<const core::Site> site = context_.site ? pipeline_->site() : nullptr;
  DecodeContext context = context_;
  context.site = site.get();
  DecodeResult decoded = DecodeReports(body, ndjson, context, recv);
  IngestReply reply;
  switch (decoded.error) {
    case DecodeError::kNone:
      break;
    case DecodeError::kNotJson:
      metrics_->ingest_bad_body.fetch_add(1, std::memory_order_relaxed);
      return {400, ErrorJson(decoded.message, "invalid_json"), 0};
    case DecodeError::kNotReports:
      metrics_->ingest_bad_body.fetch_add(1, std::memory_order_relaxed);
      return {400, ErrorJson(decoded.message, "invalid_body"), 0};
    case DecodeError::kTooDeep:
      metrics_->ingest_bad_body.fetch_add(1, std::memory_order_relaxed);
      return {400, ErrorJson(decoded.message, "too_deep"), 0};
    case DecodeError::kTooLarge:
      metrics_->ingest_bad_body.fetch_add(1, std::memory_order_relaxed);
      return {413, ErrorJson(decoded.message, "too_large"), 0};
    case DecodeError::kTooManyReports:
      metrics_->ingest_bad_body.fetch_add(1, std::memory_order_relaxed);
      return {413, ErrorJson(decoded.message, "too_many_reports"), 0};
  }
  if (!decoded.anchor_ranges.empty() && !anchor_sink_) {
    for (std::size_t i = 0; i < decoded.anchor_ranges.size(); ++i) {
      const std::size_t index = decoded.anchor_ranges_index[i];
      decoded.rejected.push_back(
          {index, "[" + std::to_string(index) + "]: anchor_ranges: not stored by this server"});
    }
    decoded.anchor_ranges.clear();
  }
  const std::size_t accepted = decoded.measurements.size() + decoded.anchor_ranges.size();
  if (!decoded.measurements.empty() && forward_) {
    const core::Status sent = forward_(decoded.measurements, decoded.raw, recv);
    if (!sent.ok()) {
      metrics_->ingest_overloaded.fetch_add(1, std::memory_order_relaxed);
      metrics_->reports_refused_overload.fetch_add(static_cast<std::int64_t>(decoded.total),
                                                   std::memory_order_relaxed);
      constexpr int kRetryAfterS = 1;
      // Reports of the body already on the bus are de-duplicated when the body comes again.
      return {503,
              OverloadedJson("bus: not acknowledged (" + sent.message() + "); retry this body",
                             kRetryAfterS),
              kRetryAfterS};
    }
  } else if (!decoded.measurements.empty()) {
    const SubmitResult result =
        pipeline_->Submit(std::move(decoded.measurements), recv, std::move(decoded.raw));
    if (result != SubmitResult::kQueued) {
      metrics_->ingest_overloaded.fetch_add(1, std::memory_order_relaxed);
      metrics_->reports_refused_overload.fetch_add(static_cast<std::int64_t>(decoded.total),
                                                   std::memory_order_relaxed);
      refused_[static_cast<std::size_t>(result)].fetch_add(1, std::memory_order_relaxed);
      std::string why;
      switch (result) {
        case SubmitResult::kQueueFull:
          why = "the engine queue is full";
          break;
        case SubmitResult::kQueueLate:
          // Accepting more would put its fixes in the file later than the flush interval.
          why = "the engine is behind (its oldest report waits longer than " +
                std::to_string(pipeline_->max_queue_age().count()) + " ms)";
          break;
        case SubmitResult::kStoreFull:
          why = "the track store is behind or failing";
          break;
        default:
          why = "the server is stopping";
          break;
      }
      constexpr int kRetryAfterS = 1;
      std::string json = OverloadedJson(
          "overloaded: " + why + "; nothing of this body was accepted, retry it", kRetryAfterS);
      return {503, std::move(json), kRetryAfterS};
    }
  }
  // Anchor ranges are stored once the body's measurements are queued (a 503 body is retried whole).
  if (!decoded.anchor_ranges.empty()) {
    const core::Status stored = anchor_sink_(decoded.anchor_ranges, recv);
    if (!stored.ok()) return {503, ErrorJson(stored.message(), "storage"), 1};
  }
  metrics_->reports_received.fetch_add(static_cast<std::int64_t>(decoded.total),
                                       std::memory_order_relaxed);
  metrics_->reports_accepted.fetch_add(static_cast<std::int64_t>(accepted),
                                       std::memory_order_relaxed);
  metrics_->reports_rejected.fetch_add(static_cast<std::int64_t>(decoded.rejected.size()),
                                       std::memory_order_relaxed);
  reply.status = 202;
  reply.body = IngestReplyJson(accepted, decoded.rejected);
  return reply;
}

}  // namespace rtls::server
