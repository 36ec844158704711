// Health of every anchor, from what the engine sees: how often it is heard, how often the fixes'
// outlier rejection drops it, its range residual against the fixes, and its range bias as seen by
// reference tags (tags at a surveyed position). States (CONTRACT.md section 3, GET
// /api/v1/anchors):
//  - silent:  no range from it for silent_after_s;
//  - suspect: rejected in more than suspect_rejected_share of the fixes it was in (over window_s,
//             once min_fixes of them), or its mean bias seen by reference tags beyond
//             bias_threshold, or, without references, its mean residual beyond residual_threshold;
//  - suspect also when the bias reference tags see has moved by more than bias_threshold since the
//             start of drift_window_s (bias_drift: a bias that drifts, which calibration follows
//             only with a lag);
//  - ok:      otherwise. A suspect anchor turns ok again below 70 % of the threshold (hysteresis).
// With online calibration applied to an anchor (core/online_calibration.h, calibration.apply), its
// residuals and its reference bias are judged on the calibrated ranges (d - bias - learnt bias):
// a constant bias the calibration has learnt is not a fault; its drift still is (bias_drift is of
// the raw ranges, so it sees the drift whatever the calibration makes of it).
// Statistics are kept in 1 s buckets over window_s (and 10 s buckets over drift_window_s for the
// residual's drift), so memory is bounded per anchor whatever the tag count.
// Residuals and biases need the ranges: they come from `ranges` reports; `twr` exchanges and
// `tdoa` blinks count as heard, and tdoa fixes' rejections count too (docs/anchors.md).
// No I/O, no clock: `now` (s) comes in with every call. Not thread safe (one owner).
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <string>
#include <unordered_map>
#include <vector>

#include "core/fix.h"
#include "core/measurement.h"
#include "core/online_calibration.h"
#include "core/site.h"
#include "core/types.h"

namespace rtls::core {

struct AnchorHealthOptions {
  double window_s = 30.0;               // reports_per_s, rejected_share, residual_mean, bias
  double silent_after_s = 10.0;         // silent after this long without a range
  double suspect_rejected_share = 0.3;  // suspect when rejected in more of its fixes than this
  int min_fixes = 20;                   // fixes in the window before the share counts
  double bias_threshold = 0.15;         // m: |mean bias seen by reference tags|
  int min_bias_samples = 10;            // reference ranges in the window before the bias counts
  double residual_threshold = 0.25;     // m: |mean residual| (when no reference tag sees it)
  int min_residuals = 20;
  double drift_window_s = 600.0;  // residual_drift: last window's mean minus this one's
  bool Valid(std::string* why) const;
};

enum class AnchorState { kOk, kSilent, kSuspect };
const char* AnchorStateName(AnchorState state);  // "ok", "silent", "suspect"

struct AnchorHealthReport {
  std::string id;
  AnchorState state = AnchorState::kOk;
  std::string reason;           // why silent / suspect ("" when ok)
  double reports_per_s = 0.0;   // ranges from it per second over the window
  double rejected_share = 0.0;  // of the fixes it was in over the window
  int fixes = 0;                // fixes it was in over the window
  double residual_mean = 0.0;   // m, d - |fix - a| (site bias removed) of the fixes that used it
  double residual_drift = 0.0;  // m, residual_mean minus the mean over drift_window_s
  double bias = 0.0;            // m, mean d - |ref - a| (site bias removed) of reference tags
  int bias_samples = 0;         // reference ranges in the window (bias is 0 without any)
  // Judged on calibrated ranges (the online calibration's bias applied to this anchor): then
  // residual_mean and bias are of d - bias - learnt bias; bias_raw is without the learnt bias.
  bool calibrated = false;
  double bias_raw = 0.0;     // m, as `bias` but never calibrated
  double bias_drift = 0.0;   // m, bias_raw now minus bias_raw at the start of drift_window_s
  double last_heard = -1.0;  // s, the latest `now` it was heard; -1: never
};

struct AnchorHealthEvent {
  std::string anchor;
  AnchorState state = AnchorState::kOk;
  std::string reason;
  double t = 0.0;
};

class AnchorHealth {
 public:
  AnchorHealth(const Site& site, AnchorHealthOptions options = {});

  // One measurement the engine took at `now` and the fixes that Push produced (any tag's).
  // `calibration`: the engine's online calibration, on the same site (the same anchors in the same
  // order), or null: residuals and biases are then judged on the raw ranges.
  void Observe(const Measurement& m, const Fix* fixes, std::size_t n_fixes, double now,
               const OnlineCalibration* calibration = nullptr);

  // The building blocks Observe uses (anchor: index into the site's anchors).
  void Heard(int anchor, double now);
  // Anchor `anchor` was in a fix: rejected or used; `residual` (m) when used and known.
  void InFix(int anchor, bool rejected, const double* residual, double now);
  // A reference tag's range bias (m, measured - true - site bias) to `anchor`; `correction` the
  // online calibration's learnt bias when it is applied to the anchor (0 when not).
  void ReferenceBias(int anchor, double bias, double now, double correction = 0.0);
  // Whether the anchor's figures from `now` on are of calibrated ranges (Observe sets it).
  void Calibrated(int anchor, bool calibrated);

  // Every anchor's figures and state at `now`, in the site's order; state changes since the last
  // call go to `events` (may be null).
  std::vector<AnchorHealthReport> Evaluate(double now, std::vector<AnchorHealthEvent>* events);

  // A new site (PUT /api/v1/site): an anchor kept with the same position and bias keeps its
  // figures and state; a moved one only when it was last heard; a new one starts unheard.
  void Rebase(const Site& site);

  const AnchorHealthOptions& options() const { return options_; }

 private:
  struct Bucket {
    std::int64_t slot = 0;  // floor(t / bucket width)
    int heard = 0, fixes = 0, rejected = 0, residuals = 0, biases = 0;
    double residual_sum = 0.0, bias_sum = 0.0;
    double raw_bias_sum = 0.0;  // bias_sum without the calibration's corrections
  };
  struct PerAnchor {
    std::deque<Bucket> recent;  // 1 s buckets over window_s
    std::deque<Bucket> slow;    // 10 s buckets over drift_window_s (residuals, raw biases)
    double last_heard = -1.0;
    bool calibrated = false;  // the latest Observe applied a calibration to it
    AnchorState state = AnchorState::kOk;
  };
  Bucket& At(std::deque<Bucket>* buckets, double width, double now);
  void Prune(PerAnchor* a, double now);

  Site site_;
  AnchorHealthOptions options_;
  std::vector<PerAnchor> anchors_;
  std::unordered_map<std::string, int> index_;        // anchor id -> index
  std::unordered_map<std::string, Vec3> references_;  // reference tag id -> surveyed position
  double start_ = -1.0;  // the first `now` seen: silent counts from here for anchors never heard
};

}  // namespace rtls::core
