// The Engine: turns measurements into fixes. Epoch assembly (TWR exchanges of one tag and time),
// ranging, the single-epoch solver with outlier rejection, the tracker per moving tag, the static
// estimator per item, zone membership and zone statistics. The server, the evaluation tool and the
// benchmarks all drive this one class.
//
// No I/O, no clock, no threads: `now` (the receive clock, s) comes in with every call. Not thread
// safe: the server owns one Engine on its pipeline worker.
#pragma once

#include <map>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/bounds.h"
#include "core/fix.h"
#include "core/item_estimate.h"
#include "core/item_estimator.h"
#include "core/lane_constraint.h"
#include "core/measurement.h"
#include "core/online_calibration.h"
#include "core/proximity.h"
#include "core/range_offset.h"
#include "core/ranging.h"
#include "core/site.h"
#include "core/site_geometry.h"
#include "core/solution.h"
#include "core/stats.h"
#include "core/tracker.h"
#include "core/types.h"

namespace rtls::core {

// The single-epoch solver as the Engine runs it: outliers (NLOS) identified and dropped.
inline SolverOptions DefaultEngineSolverOptions() {
  SolverOptions o;
  o.rejection = OutlierRejection::kAuto;
  return o;
}

// The tracker as the Engine runs it: range updates Huber-weighted (k = 1.345, 95 % efficiency at
// Gaussian noise), since a tag that ranges one anchor at a time has no epoch to vote an NLOS
// range out (on inrol-3d-twr: 3D RMSE 0.154 -> 0.146 m, docs/accuracy-real.md).
inline TrackerOptions DefaultEngineTrackerOptions() {
  TrackerOptions o;
  o.range_huber = 1.345;
  return o;
}

// What the zones' predicted accuracy assumes a tag can use: the Cramer-Rao bound at each point of
// a zone outside the racks, from the anchors in line of sight (no rack in between) within
// max_range, at most max_links of them (TOA; the nearest), as a TWR tag ranges with a few anchors
// an epoch. Points where fewer anchors than a fix needs are usable count as not covered.
struct PredictionOptions {
  double max_range = 40.0;    // m
  int max_links = 6;          // TOA anchors per epoch; 0: all in range
  bool line_of_sight = true;  // only anchors no rack stands in front of
};

// The grid of the zones' predicted accuracy (ZoneStats::predicted_*): the Cramer-Rao bound at the
// site's tag height, cells inside a rack left out, only anchors within max_range and in line of
// sight, at most max_links of them (TOA, the nearest). The engine's zones use step 1 m; GET
// /api/v1/accuracy/grid draws the same prediction. The options refer to `site`, `anchors` (the
// site's anchor positions) and `los`, which must outlive them.
GridOptions PredictionGridOptions(const Site& site, const PredictionOptions& prediction,
                                  const std::vector<Vec3>& anchors, const LosIndex& los,
                                  double step);

struct EngineOptions {
  TwrFormula twr_formula = TwrFormula::kAsymmetric;
  double twr_window = 0.05;  // s of receive time before a TWR epoch closes by itself
  SolverOptions solver = DefaultEngineSolverOptions();
  bool tracking = true;  // run a tracker for agv / person / unknown tags
  TrackerOptions tracker = DefaultEngineTrackerOptions();  // its height is set per tag
  // Tracked tags: learn each tag's common range offset (its antenna delay; core/range_offset.h)
  // from its epoch fits, and subtract it from its TOA ranges (not learned from one range a report).
  bool range_offset = true;
  RangeOffsetOptions offset;
  // m: sigma of the prior on a tag's height (the site's tag_height) when the anchors all hang at
  // about one height and the height is solved from the ranges; 0: no prior.
  double height_prior_sigma = 1.5;
  // s: a track of a tag that ranges one anchor at a time starts from the newest range to each
  // anchor within this window (no epoch of such a tag has enough ranges for a fix).
  double range_init_window = 0.3;
  bool lane_constraint = true;  // AGVs: soft constraint to the aisle they drive along
  LaneOptions lane;
  ItemEstimatorOptions item;  // items' dwell, NLOS and move test; height and sigma set per tag
  double zone_margin = 0.3;   // m: enter a zone when inside by this much, exit when outside by it
  double live_window = 60.0;  // s of measurement time for the zones' live statistics
  bool strict_tags = false;   // reject reports of tags the site does not list
  PredictionOptions prediction;  // the zones' predicted accuracy
  ProximityOptions proximity;    // AGV-person proximity events (core/proximity.h); off by default
  // Per-anchor range biases learnt from reference tags; applied to every tag's ranges only with
  // calibration.apply (off by default: a reference tag that sees an anchor through a rack would
  // teach every tag its NLOS excess).
  OnlineCalibrationOptions calibration;
};

struct ZoneEvent {
  std::string tag;
  std::string zone;
  bool enter = true;
  double t = 0.0;
};

struct ZoneStats {
  double predicted_rmse = 0.0;  // Cramer-Rao bound over the zone, m
  double predicted_cep95 = 0.0;
  ErrorStats measured;       // reference tags (and other fixes with known truth) in the zone
  double fixes_per_s = 0.0;  // live: last live_window
  double residual_rms = 0.0;
  double outlier_share = 0.0;
};

// What one Push produced.
struct EngineOutput {
  std::vector<Fix> fixes;
  std::vector<ZoneEvent> events;
  std::vector<ProximityEvent> proximity;
};

class Engine {
 public:
  explicit Engine(Site site, EngineOptions options = {});
  ~Engine();
  Engine(const Engine&) = delete;
  Engine& operator=(const Engine&) = delete;

  // Validates one measurement against the site (known anchors, finite values) and feeds it.
  // A measurement that is refused changes nothing; the Status names the field ("ranges[2].anchor").
  Status Push(const Measurement& m, double now, EngineOutput* out);
  // Closes the TWR epochs whose window has passed by `now`; call it every few tens of ms.
  void Tick(double now, EngineOutput* out);
  // Closes every open epoch now (at a clean stop).
  void Flush(EngineOutput* out);

  const Site& site() const;
  const EngineOptions& options() const;
  // The latest fix of every tag that has one, and of one tag.
  std::vector<Fix> Latest() const;
  const Fix* Latest(const std::string& tag) const;
  // Kind of a tag known to the site or seen in reports.
  TagKind KindOf(const std::string& tag) const;
  std::vector<std::string> Tags() const;  // every tag listed or seen, sorted
  std::optional<ItemEstimate> Item(const std::string& tag) const;
  // Statistics of zone `zone_id` at measurement time `t_now`.
  ZoneStats Stats(const std::string& zone_id, double t_now) const;
  // What the online calibration learnt per anchor, in the site's order.
  std::vector<AnchorBiasEstimate> Calibration() const;
  // Takes a tag up where another engine left it (--bus: a shard taken over from a node that died;
  // `last` is the tag's latest stored fix): the tag's track restarts at `last` (its position,
  // covariance and time, velocity unknown), its zone membership is `last`'s zone (no second
  // "enter"), and `last` is its latest fix. What else the other engine had learnt of the tag (its
  // range offset, an item's dwell, a TWR epoch being assembled) starts again. A measurement older
  // than `last` afterwards still gives a fix, unfiltered, as any late one does. A tag the site
  // does not list is ignored with strict_tags; a fix with a non-finite position is ignored.
  void Resume(const Fix& last);
  // Takes over what `previous` (an engine on an earlier site) learnt of the anchors this site keeps
  // with the same id, position and bias; the others start again.
  void CarryOver(const Engine& previous);
  // The online calibration itself (its Correction is what a tag's range to an anchor, by the
  // site's index, loses before the solve) and everything it keeps per anchor, for a restart.
  const OnlineCalibration& online_calibration() const;
  std::vector<SavedAnchorCalibration> SaveCalibration() const;
  // Restores the saved anchors this site has with the same id, position and bias; the number
  // restored (the others start again, as after CarryOver).
  int RestoreCalibration(const std::vector<SavedAnchorCalibration>& saved);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rtls::core
