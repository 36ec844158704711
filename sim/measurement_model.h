// How the anchors see a tag at a known position: the simulated measurement models.
//   ranges:  d_i = |p - a_i| + bias_i + n_i + [NLOS] b_i,  n_i ~ N(0, sigma^2),
//            b_i ~ Exp(nlos_bias_mean) + |N(0, nlos_extra_sigma^2)| when a-p crosses a shelf prism.
//   twr:     the same measured distance d_i as a time of flight tof = d_i / c, turned into the four
//            intervals of a double-sided exchange by clocks running at (1 + e) of true time
//            (e per device, seeded, within +-crystal_ppm): ra = (1+e_t)(2 tof + Db), db = (1+e_a) Db,
//            rb = (1+e_a)(2 tof + Da), da = (1+e_t) Da (Db, Da: true reply delays). The asymmetric
//            formula (ra rb - da db) / (ra + rb + da + db) recovers tof to within ~tof * ppm.
//   tdoa:    toa_i = tau + (|p - a_i| + bias_i + n_i + [NLOS] b_i) / c + s_i, n_i ~ N(0, (tdoa_sigma
//            / sqrt 2)^2) so that a difference has sigma tdoa_sigma, s_i ~ N(0, sync_sigma^2) the
//            anchors' sync error; tau the emission time in the anchors' clock (kept below 100 s so
//            doubles keep picosecond resolution).
// Links beyond max_range are dropped, and any link with probability dropout.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/measurement.h"
#include "core/site.h"
#include "core/site_geometry.h"
#include "core/types.h"
#include "sim/random.h"

namespace rtls::sim {

enum class ReportType { kRanges, kTwr, kTdoaArrivals, kTdoaPairs, kSiteDefault };

struct MeasureOptions {
  // kSiteDefault: ranges for radio.mode twr, arrivals for tdoa.
  ReportType type = ReportType::kSiteDefault;
  double range_sigma = -1.0;     // m; < 0: the site's radio.range_sigma
  double tdoa_sigma = -1.0;      // m; < 0: the site's radio.tdoa_sigma
  bool nlos = true;              // model shelves blocking the direct path
  double nlos_bias_mean = 0.4;   // m, mean of the exponential positive bias
  double nlos_extra_sigma = 0.1; // m, extra spread of an NLOS range
  // Chance that an NLOS link shows the DW1000's hint (rssi - fp_rssi > 6 dB), and that a LOS link
  // shows it falsely.
  double nlos_hint_probability = 0.7;
  double false_hint_probability = 0.03;
  bool rssi = true;              // fill rssi / fp_rssi of ranges
  double max_range = 60.0;       // m; links beyond are never reported
  double dropout = 0.02;         // probability of losing any one link
  // TWR exchange.
  core::TimeUnit twr_unit = core::TimeUnit::kDwTicks;  // ticks are rounded to whole ticks
  bool twr_single_sided = false; // only ra and db
  double crystal_ppm = 10.0;     // each device's clock offset is uniform in +-crystal_ppm
  double reply_delay = 300e-6;   // s, responder's nominal reply delay Db
  double reply_delay_initiator = 450e-6;  // s, initiator's nominal reply delay Da
  double reply_jitter = 20e-6;   // s, uniform jitter on each reply delay
  // TDOA.
  double sync_sigma = 0.0;       // s, anchors' clock sync error per arrival
  // Seeds the devices' crystal offsets: an anchor's from (clock_seed, its index), a tag's from
  // (clock_seed, its id), so every model of one run agrees on them.
  std::uint64_t clock_seed = 7;
};

// One report and the truth beside it.
struct SimReport {
  core::Measurement m;
  double t = 0.0;               // measurement time, s (== the measurement's own t)
  std::string tag;
  core::Vec3 true_pos = core::Vec3::Zero();
  core::Vec3 true_vel = core::Vec3::Zero();
  std::vector<std::string> nlos_anchors;  // anchors whose direct path was blocked (reported ones)
};

// Turns a tag's true position into reports, with its own seeded random stream. The evaluation tool
// uses it directly on scripted trajectories; the Simulator uses one per tag.
class MeasurementModel {
 public:
  // `site` and `los` must outlive the model (the Simulator owns both); los may be nullptr (no NLOS).
  MeasurementModel(const core::Site* site, const core::LosIndex* los, MeasureOptions options,
                   std::uint64_t seed);

  // Appends the reports of one epoch of `tag` at time t: one RangeEpoch, one TwrExchange per
  // reported anchor (all with the same t), or one TdoaBlink. Nothing when no link survives (ranges,
  // tdoa) — a caller wanting empty epochs can check. `seq` is the TDOA blink's sequence number.
  void Measure(const std::string& tag, const core::Vec3& pos, const core::Vec3& vel, double t,
               std::uint32_t seq, std::vector<SimReport>* out);

  ReportType type() const { return type_; }
  double range_sigma() const { return range_sigma_; }
  double tdoa_sigma() const { return tdoa_sigma_; }
  const MeasureOptions& options() const { return options_; }
  // A tag's and an anchor's crystal offset (fraction, e.g. 4e-6), as the TWR model uses them.
  double TagClockOffset(const std::string& tag) const;
  double AnchorClockOffset(int anchor_index) const;

 private:
  struct Link {
    int anchor = 0;
    double measured = 0.0;  // m, the distance the radio measures (noise, bias and NLOS included)
    double truth = 0.0;     // m
    bool nlos = false;
  };
  // The surviving links of one epoch into links_ (reused, no allocation once warm).
  void Links(const core::Vec3& pos, double noise_sigma);

  const core::Site* site_;
  const core::LosIndex* los_;
  MeasureOptions options_;
  ReportType type_ = ReportType::kRanges;
  double range_sigma_ = 0.05;
  double tdoa_sigma_ = 0.05;
  Random rng_;
  std::vector<double> anchor_offsets_;  // per anchor, from the seed alone (shared by all tags)
  std::vector<Link> links_;
};

// A scripted trajectory sample.
struct TrajectoryPoint {
  double t = 0.0;
  core::Vec3 pos = core::Vec3::Zero();
  core::Vec3 vel = core::Vec3::Zero();
};

// Samples a polyline walked at constant `speed` (m/s) every 1 / rate_hz s from t0, ending with the
// last vertex. An empty or single-point path gives that point once.
std::vector<TrajectoryPoint> SamplePath(const std::vector<core::Vec3>& polyline, double speed,
                                        double rate_hz, double t0 = 0.0);
// A static point sampled every 1 / rate_hz s over [t0, t0 + duration).
std::vector<TrajectoryPoint> SampleStatic(const core::Vec3& pos, double duration, double rate_hz,
                                          double t0 = 0.0);
// The 2D polyline of an aisle lifted to height z (for SamplePath).
std::vector<core::Vec3> AislePath(const core::Aisle& aisle, double z, bool reverse = false);

}  // namespace rtls::sim
