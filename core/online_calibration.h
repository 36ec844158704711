// Per-anchor range biases learnt online from reference tags (tags at a surveyed `pos`,
// site.tags[]).
//   e_kj = d_kj - bias_j - |ref_k - a_j|        one reference range to anchor j (site bias removed)
//   b_j  = exponentially weighted mean of e_kj, time constant tau: follows a drift on that scale
// Once an anchor has min_samples, a sample farther than gate from b_j is counted and not used (a
// reference range through a rack or a person). Corrected range of any tag: d - bias_j - b_j, only
// with `apply` and once the anchor has min_samples. The standard error assumes independent samples
// (consecutive ranges are not quite, so read it as a lower bound). A history point per anchor every
// history_interval_s, the newest history_len kept. The batch counterpart with Ceres is
// core/batch/anchor_calibration.h. No I/O, no clock: `t` (s) comes with every sample. Not thread
// safe (the Engine owns one).
#pragma once

#include <cstddef>
#include <deque>
#include <string>
#include <vector>

namespace rtls::core {

struct OnlineCalibrationOptions {
  bool apply = false;              // correct every tag's ranges by the learnt biases
  double time_constant_s = 300.0;  // s: the exponential forgetting's time constant
  int min_samples = 50;            // reference ranges before an anchor's bias is used or gated
  double gate_m = 0.5;             // m: a sample this far from the estimate is not used
  double history_interval_s = 60.0;
  int history_len = 1440;  // 24 h at one point a minute
  bool Valid(std::string* why) const;
};

struct CalibrationPoint {
  double t = 0.0;
  double bias = 0.0;   // m
  double sigma = 0.0;  // m
  int samples = 0;     // used up to t
};

struct AnchorBiasEstimate {
  double bias = 0.0;                      // m, learnt (0 before any sample)
  double sigma = 0.0;                     // m, its standard error (0 before two samples)
  int samples = 0;                        // reference ranges used
  int gated = 0;                          // reference ranges refused by the gate
  double last_t = -1.0;                   // s, the newest sample's time; -1: none
  bool applied = false;                   // corrections use it (apply and samples >= min_samples)
  std::vector<CalibrationPoint> history;  // oldest first
};

// Everything OnlineCalibration keeps of one anchor: what a restart restores (the server keeps it
// in its SQLite file, db/calibration_store.h).
struct AnchorCalibrationState {
  double weight = 0.0;  // sum of the forgetting weights
  double mean = 0.0;    // the learnt bias, m
  double m2 = 0.0;      // weighted sum of squared deviations
  int samples = 0;
  int gated = 0;
  double last_t = -1.0;
  double next_history_t = -1.0;
  std::vector<CalibrationPoint> history;  // oldest first
};

// One anchor's state with what it was learnt for: restored only to an anchor of the same id,
// position and site bias (as across a PUT /api/v1/site).
struct SavedAnchorCalibration {
  std::string anchor;
  double x = 0.0, y = 0.0, z = 0.0;  // its position, m
  double site_bias = 0.0;            // its site-file bias, m
  AnchorCalibrationState state;
};

class OnlineCalibration {
 public:
  OnlineCalibration(std::size_t anchors, OnlineCalibrationOptions options);

  // One reference range's error `e` (m, as above) to anchor `anchor` at time `t`.
  void Observe(int anchor, double e, double t);
  // What to subtract from a range to `anchor` (m): b_j when applied, else 0.
  double Correction(int anchor) const;
  bool Applied(int anchor) const;  // corrections use its bias (apply, and min_samples reached)
  AnchorBiasEstimate Estimate(int anchor) const;
  std::size_t anchors() const { return anchors_.size(); }
  const OnlineCalibrationOptions& options() const { return options_; }
  // Takes over anchor `from`'s state of `other` as anchor `to`'s (a new site keeping an anchor).
  void CarryFrom(const OnlineCalibration& other, int from, int to);
  AnchorCalibrationState State(int anchor) const;
  // Replaces anchor `anchor`'s state; false (nothing changed) when it is not one a calibration
  // could have made (negative counts or weight, a non-finite figure, history out of order).
  bool Restore(int anchor, const AnchorCalibrationState& state);

 private:
  struct PerAnchor {
    double weight = 0.0;  // sum of the forgetting weights
    double mean = 0.0;
    double m2 = 0.0;  // weighted sum of squared deviations
    int samples = 0;
    int gated = 0;
    double last_t = -1.0;
    double next_history_t = -1.0;
    std::deque<CalibrationPoint> history;
  };
  double Sigma(const PerAnchor& a) const;

  OnlineCalibrationOptions options_;
  std::vector<PerAnchor> anchors_;
};

}  // namespace rtls::core
