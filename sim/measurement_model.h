// How the anchors see a tag at a known position: the simulated measurement models.
//   ranges:  d_i = |p - a_i| + bias_i + n_i + b_i,  n_i ~ N(0, sigma^2), b_i >= 0 the NLOS excess
//            of the racks the straight path a_i-p crosses (NlosModel below), 0 in line of sight.
//   twr:     the same measured distance d_i as a time of flight tof = d_i / c, turned into the four
//            intervals of a double-sided exchange by clocks running at (1 + e) of true time
//            (e per device, seeded, within +-crystal_ppm): ra = (1+e_t)(2 tof + Db), db = (1+e_a)
//            Db, rb = (1+e_a)(2 tof + Da), da = (1+e_t) Da (Db, Da: true reply delays). The
//            asymmetric formula (ra rb - da db) / (ra + rb + da + db) recovers tof to within ~tof *
//            ppm.
//   tdoa:    toa_i = tau + (|p - a_i| + bias_i + n_i + b_i) / c + s_i, n_i ~ N(0, (tdoa_sigma
//            / sqrt 2)^2) so that a difference has sigma tdoa_sigma, s_i ~ N(0, sync_sigma^2) the
//            anchors' sync error; tau the emission time in the anchors' clock (kept below 100 s so
//            doubles keep picosecond resolution).
// Links beyond max_range are dropped, and any link with probability dropout. Ranges and TWR report
// at most max_links anchors per epoch, TDOA at most kMaxAnchorsPerEpoch: the strongest, ranked by
// distance and the modelled loss through goods (line of sight first).
//
// NLOS, NlosModel::kRacks (the default). A rack full of goods is not a wall: following the split of
// UWB ranging errors into a detected direct path (DDP, the path through the obstacle is delayed a
// little) and an undetected direct path (UDP, the first path found is a reflection, errors of
// decimetres to metres) of B. Alavi and K. Pahlavan, "Modeling of the TOA-based distance
// measurement error using UWB indoor radio measurements", IEEE Commun. Lett. 10(4), 2006, each rack
// crossing k with L_k m of path through the goods (deeper than rack_top_layer below the top)
//   loses the direct path with probability  P_k = 1 - exp(-L_k / rack_block_length)   (UDP), then
//     the link is lost altogether with probability rack_drop, else delayed by
//     Exp(rack_udp_bias_mean)
//   otherwise (DDP) is delayed by  rack_ddp_bias_per_m * L_k + |N(0, rack_ddp_sigma^2)|
// and the excess of the racks crossed adds up (so the bias grows with the number of racks crossed,
// and a link through several racks has mostly lost its direct path). A link that only clips a
// rack's top layer, or goes over the racks, is thus almost unbiased. The DDP excess is the slower
// propagation through the goods ((sqrt(eps_r) - 1) per metre of material: ~0.1 m/m for
// cardboard-and-air loads of eps_r ~ 1.5 at half fill); the UDP figures follow the old default (0.4
// m mean) and should be fitted to a site's measurements: they are assumptions, not measured values.
// NlosModel::kUniform (the previous model, shelves as walls): every crossing link gets
// Exp(nlos_bias_mean) + |N(0, nlos_extra_sigma^2)|.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/measurement.h"
#include "core/site.h"
#include "core/site_geometry.h"
#include "core/solution.h"
#include "core/types.h"
#include "sim/random.h"

namespace rtls::sim {

enum class ReportType { kRanges, kTwr, kTdoaArrivals, kTdoaPairs, kSiteDefault };
enum class NlosModel { kRacks, kUniform };  // see the top of this file

struct MeasureOptions {
  // kSiteDefault: ranges for radio.mode twr, arrivals for tdoa.
  ReportType type = ReportType::kSiteDefault;
  double range_sigma = -1.0;  // m; < 0: the site's radio.range_sigma
  double tdoa_sigma = -1.0;   // m; < 0: the site's radio.tdoa_sigma
  bool nlos = true;           // model shelves blocking the direct path
  NlosModel nlos_model = NlosModel::kRacks;
  // kRacks (see the top of the file).
  double rack_top_layer = 0.5;     // m below a rack's top that count as its light top
  double rack_block_length = 1.5;  // m of goods with a 1 - 1/e chance of losing the direct path
  // Chance that a rack which hides the direct path loses the link altogether. 0: a reflection off
  // the roof or the next rack is always found (the UDP case of Alavi and Pahlavan), the hardest
  // case for the solver.
  double rack_drop = 0.0;
  double rack_udp_bias_mean = 0.4;   // m, exponential excess of a reflected first path, per rack
  double rack_ddp_bias_per_m = 0.1;  // m of excess per m of goods when the direct path gets through
  double rack_ddp_sigma = 0.02;      // m, spread of that excess per rack (half-normal)
  double ddp_hint_probability = 0.2;  // DW1000 hint on a link whose direct path got through a rack
  // Extra path loss through goods and when the direct path is lost (dB), only used to rank links
  // for max_links (assumptions: pallets of mixed goods attenuate ~1.5 dB per 10 cm at 6.5 GHz).
  double rack_loss_db_per_m = 15.0;
  double rack_udp_loss_db = 10.0;
  // kUniform, and the spread added once to any link whose direct path was lost (both models).
  double nlos_bias_mean = 0.4;    // m, mean of the exponential positive bias (kUniform)
  double nlos_extra_sigma = 0.1;  // m, extra spread of an NLOS range
  // Chance that a link whose direct path was lost shows the DW1000's hint (rssi - fp_rssi > 6 dB),
  // and that a LOS link shows it falsely.
  double nlos_hint_probability = 0.7;
  double false_hint_probability = 0.03;
  bool rssi = true;  // fill rssi / fp_rssi of ranges
  // m; links beyond are never reported. 40 m: an indoor reach for DW1000-class radios at 6.8 Mb/s
  // (an assumption; a clear line of sight reaches further, a path through racks less).
  double max_range = 40.0;
  double dropout = 0.02;  // probability of losing any one link
  // Ranges / TWR: a tag ranges with at most this many anchors per epoch, the strongest ones (LOS
  // before NLOS, then nearest); <= 0 or above kMaxAnchorsPerEpoch: kMaxAnchorsPerEpoch. TDOA
  // blinks are heard by every anchor in range (at most kMaxAnchorsPerEpoch, the strongest).
  int max_links = 6;
  // TWR exchange.
  core::TimeUnit twr_unit = core::TimeUnit::kDwTicks;  // ticks are rounded to whole ticks
  bool twr_single_sided = false;                       // only ra and db
  double crystal_ppm = 10.0;              // each device's clock offset is uniform in +-crystal_ppm
  double reply_delay = 300e-6;            // s, responder's nominal reply delay Db
  double reply_delay_initiator = 450e-6;  // s, initiator's nominal reply delay Da
  double reply_jitter = 20e-6;            // s, uniform jitter on each reply delay
  // TDOA.
  double sync_sigma = 0.0;  // s, anchors' clock sync error per arrival
  // Seeds the devices' crystal offsets: an anchor's from (clock_seed, its index), a tag's from
  // (clock_seed, its id), so every model of one run agrees on them.
  std::uint64_t clock_seed = 7;
};

// One report and the truth beside it.
struct SimReport {
  core::Measurement m;
  double t = 0.0;  // measurement time, s (== the measurement's own t)
  std::string tag;
  core::Vec3 true_pos = core::Vec3::Zero();
  core::Vec3 true_vel = core::Vec3::Zero();
  // Reported anchors whose straight path crosses a shelf prism, and of those the ones whose direct
  // path was lost (kRacks: UDP; kUniform: all of them) and whose range is biased by decimetres.
  std::vector<std::string> nlos_anchors;
  std::vector<std::string> blocked_anchors;
};

// Turns a tag's true position into reports, with its own seeded random stream. The evaluation tool
// uses it directly on scripted trajectories; the Simulator uses one per tag.
class MeasurementModel {
 public:
  // `site` and `los` must outlive the model (the Simulator owns both); los may be nullptr (no
  // NLOS).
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
    bool nlos = false;      // the straight path crosses a shelf prism
    bool blocked = false;   // ... and the direct path was lost (a reflection was measured)
    double score = 0.0;     // ordering for max_links (lower: stronger)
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
  std::vector<core::ShelfCrossing> crossings_;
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
