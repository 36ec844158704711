// The anchors' REST side (registered by RegisterAnchorRoutes, routes.h) and what feeds it
// (docs/anchors.md):
//   GET  /api/v1/anchors         every anchor with its health (CONTRACT.md v1.1 section 3)
//   POST /api/v1/anchors/survey  (admin) runs the self-survey on the stored anchor-to-anchor ranges
//                                and answers the proposed positions and the change against the site
//                                file; nothing moves until an admin applies it.
// AnchorService owns the anchor-range store (db/anchor_range_store.h), the health monitor
// (core/anchor_health.h) fed by the pipeline worker, a thread that evaluates health every
// evaluate_interval_s and publishes state changes ({"type": "anchor", ...}) to /ws/live, and an
// optional webhook thread (POST with timeout and retries; a full queue drops the oldest event,
// so nothing here ever waits on the webhook). Thread safe.
// It also keeps the engine's online calibration across restarts (db/calibration_store.h, in the
// same SQLite file): restored by AttachPipeline, saved every kCalibrationSaveS by the evaluation
// thread and once more at Stop.
#pragma once

#include <cstddef>
#include <functional>
#include <memory>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "core/fix.h"
#include "core/measurement.h"
#include "core/online_calibration.h"
#include "core/site.h"
#include "server/settings.h"

namespace rtls::core {
class Engine;
}  // namespace rtls::core

namespace rtls::server {

class Pipeline;

struct AnchorAnswer {
  int status = 200;
  std::string body;  // JSON
};

class AnchorService {
 public:
  // `db_path`: the server's SQLite file (the ranges' table sits beside the tracks); "": none kept
  // (a PostgreSQL track store), anchor_ranges reports are then rejected naming why. Throws
  // db::DbError when it cannot be opened.
  AnchorService(core::Site site, AnchorSettings settings, const std::string& db_path);
  ~AnchorService();  // Stop()
  AnchorService(const AnchorService&) = delete;
  AnchorService& operator=(const AnchorService&) = delete;

  // s between two saves of the calibration (and one at Stop).
  static constexpr double kCalibrationSaveS = 60.0;

  // Before Start and before the pipeline starts: restores the calibration a previous run saved
  // into the pipeline's engine, observes the pipeline's measurements (Observe) and saves its
  // calibration from then on. The pipeline must outlive Stop.
  void AttachPipeline(Pipeline* pipeline);
  // `publish`: hands one /ws/live message (JSON text) on; may be empty. Starts the threads.
  void Start(std::function<void(std::string)> publish);
  void Stop();

  // Ingest (connection threads): stores the reports; false with a reason when the store fails.
  core::Status AddRanges(const std::vector<core::AnchorRangeReport>& reports, double recv);
  // The pipeline worker, after each Engine::Push: the measurement and the fixes it produced.
  // With `engine`, residuals and biases of anchors its calibration corrects are judged calibrated.
  void Observe(const core::Measurement& m, const core::Fix* fixes, std::size_t n, double recv,
               const core::Engine* engine = nullptr);
  // Saves the attached pipeline's calibration now (the evaluation thread's step); false when there
  // is nowhere to keep it or the engine did not answer. Anchors restored by AttachPipeline: below.
  bool SaveCalibration();
  int restored_calibrations() const;

  // `calibration`: the engine's online calibration per anchor id (core::Engine::Calibration), shown
  // as each anchor's `calibration`; null: not shown (the engine was busy).
  using Calibration = std::vector<std::pair<std::string, core::AnchorBiasEstimate>>;
  AnchorAnswer AnchorsJson(const Calibration* calibration = nullptr);
  // `body`: "" or {"since": t, "origin": id, "axis": id, "plane": id, "delays": bool,
  // "height_prior_sigma": m}.
  AnchorAnswer Survey(std::string_view body);
  std::string MetricsText();  // per-anchor Prometheus metrics
  // Evaluates health at `now` and publishes the state changes (the evaluation thread's step;
  // tests call it with their own clock).
  void EvaluateNow(double now);
  // The site replaced (PUT /api/v1/site): anchors kept with the same position and bias keep their
  // figures, moved ones keep only when they were last heard (core::AnchorHealth::Rebase).
  void SetSite(const core::Site& site);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rtls::server
