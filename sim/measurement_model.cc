#include "sim/measurement_model.h"

#include <algorithm>
#include <cmath>
#include <utility>

namespace rtls::sim {
namespace {

using core::Vec3;

// DW1000 tick: 1 / (128 * 499.2 MHz), about 15.65 ps.
constexpr double kDwTick = 1.0 / (128.0 * 499.2e6);
// The emission time in the anchors' clock wraps at this many seconds, so that arrival times stay
// small doubles (resolution ~1e-14 s) whatever the absolute measurement time.
constexpr double kTdoaClockWrap = 100.0;

// A crystal offset in [-ppm, ppm] * 1e-6 from a seed alone.
double OffsetFromSeed(std::uint64_t seed, double ppm) {
  Random r(seed);
  return r.Uniform(-ppm, ppm) * 1e-6;
}

}  // namespace

MeasurementModel::MeasurementModel(const core::Site* site, const core::LosIndex* los,
                                   MeasureOptions options, std::uint64_t seed)
    : site_(site), los_(los), options_(std::move(options)), rng_(seed) {
  type_ = options_.type;
  if (type_ == ReportType::kSiteDefault) {
    type_ = site_->radio.mode == core::RadioMode::kTdoa ? ReportType::kTdoaArrivals
                                                        : ReportType::kRanges;
  }
  range_sigma_ = options_.range_sigma >= 0.0 ? options_.range_sigma : site_->radio.range_sigma;
  tdoa_sigma_ = options_.tdoa_sigma >= 0.0 ? options_.tdoa_sigma : site_->radio.tdoa_sigma;
  anchor_offsets_.resize(site_->anchors.size());
  for (size_t i = 0; i < anchor_offsets_.size(); ++i) {
    anchor_offsets_[i] =
        OffsetFromSeed(MixSeed(options_.clock_seed) ^ (i + 1), options_.crystal_ppm);
  }
  links_.reserve(site_->anchors.size());
}

double MeasurementModel::TagClockOffset(const std::string& tag) const {
  return OffsetFromSeed(MixSeed(options_.clock_seed) ^ HashId(tag), options_.crystal_ppm);
}

double MeasurementModel::AnchorClockOffset(int anchor_index) const {
  if (anchor_index < 0 || static_cast<size_t>(anchor_index) >= anchor_offsets_.size()) return 0.0;
  return anchor_offsets_[static_cast<size_t>(anchor_index)];
}

void MeasurementModel::Links(const Vec3& pos, double noise_sigma) {
  links_.clear();
  const auto& anchors = site_->anchors;
  const bool geometry = options_.nlos && los_ != nullptr && !los_->empty();
  for (size_t i = 0; i < anchors.size(); ++i) {
    const double truth = (anchors[i].pos - pos).norm();
    if (truth > options_.max_range) continue;
    if (options_.dropout > 0.0 && rng_.Chance(options_.dropout)) continue;
    Link link;
    link.anchor = static_cast<int>(i);
    link.truth = truth;
    double excess = 0.0;
    double goods = 0.0;  // m of the path through racks' goods
    bool lost = false;
    if (geometry && options_.nlos_model == NlosModel::kUniform) {
      link.nlos = los_->Blocked(anchors[i].pos, pos);
      link.blocked = link.nlos;
    } else if (geometry) {
      link.nlos = los_->Crossings(anchors[i].pos, pos, options_.rack_top_layer, &crossings_) > 0;
      for (const core::ShelfCrossing& c : crossings_) {
        goods += c.deep_length;
        const double block = options_.rack_block_length > 0.0
                                 ? 1.0 - std::exp(-c.deep_length / options_.rack_block_length)
                                 : (c.deep_length > 0.0 ? 1.0 : 0.0);
        if (block > 0.0 && rng_.Chance(block)) {
          // Undetected direct path: a reflection is the first path found, or nothing is.
          link.blocked = true;
          if (rng_.Chance(options_.rack_drop)) lost = true;
          excess += rng_.Exponential(options_.rack_udp_bias_mean);
        } else {
          // Detected direct path, delayed by the goods it went through.
          excess += options_.rack_ddp_bias_per_m * c.deep_length +
                    std::abs(rng_.Normal(options_.rack_ddp_sigma));
        }
      }
    }
    if (lost) continue;
    double d = truth + anchors[i].bias + rng_.Normal(noise_sigma) + excess;
    if (link.blocked) {
      // The direct path is blocked: the first detectable path is longer (always positive).
      if (options_.nlos_model == NlosModel::kUniform)
        d += rng_.Exponential(options_.nlos_bias_mean);
      d += std::abs(rng_.Normal(options_.nlos_extra_sigma));
    }
    link.measured = std::max(d, 0.0);
    // Received power falls with distance (free space: 20 log10 d) and with the goods in the way:
    // rank by the distance at which a clear link would be as weak. LOS links come first, then
    // those over the racks' tops, then through them.
    const double loss_db =
        options_.rack_loss_db_per_m * goods + (link.blocked ? options_.rack_udp_loss_db : 0.0);
    link.score = truth * std::pow(10.0, std::min(loss_db, 200.0) / 20.0);
    links_.push_back(link);
  }
  const bool tdoa = type_ == ReportType::kTdoaArrivals || type_ == ReportType::kTdoaPairs;
  int cap = tdoa ? core::kMaxAnchorsPerEpoch : options_.max_links;
  if (cap <= 0 || cap > core::kMaxAnchorsPerEpoch) cap = core::kMaxAnchorsPerEpoch;
  if (links_.size() > static_cast<size_t>(cap)) {
    // Keep the strongest `cap`, then restore anchor order (reports list anchors in site order).
    std::nth_element(links_.begin(), links_.begin() + cap, links_.end(),
                     [](const Link& a, const Link& b) { return a.score < b.score; });
    links_.resize(static_cast<size_t>(cap));
    std::sort(links_.begin(), links_.end(),
              [](const Link& a, const Link& b) { return a.anchor < b.anchor; });
  }
}

void MeasurementModel::Measure(const std::string& tag, const Vec3& pos, const Vec3& vel, double t,
                               std::uint32_t seq, std::vector<SimReport>* out) {
  const bool tdoa = type_ == ReportType::kTdoaArrivals || type_ == ReportType::kTdoaPairs;
  // Arrival noise of sigma / sqrt(2) makes a difference of two arrivals have sigma tdoa_sigma.
  Links(pos, tdoa ? tdoa_sigma_ / std::sqrt(2.0) : range_sigma_);
  const auto& anchors = site_->anchors;

  auto new_report = [&]() -> SimReport& {
    out->emplace_back();
    SimReport& r = out->back();
    r.t = t;
    r.tag = tag;
    r.true_pos = pos;
    r.true_vel = vel;
    return r;
  };

  switch (type_) {
    case ReportType::kRanges:
    case ReportType::kSiteDefault: {
      if (links_.empty()) return;
      SimReport& r = new_report();
      core::RangeEpoch epoch;
      epoch.tag = tag;
      epoch.t = t;
      epoch.ranges.reserve(links_.size());
      for (const Link& l : links_) {
        core::Range range;
        range.anchor = anchors[static_cast<size_t>(l.anchor)].id;
        range.d = l.measured;
        if (options_.rssi) {
          // Free-space-like power (about -81 dBm at 20 m), weaker through a shelf; the first path
          // is close to it when LOS and well below it when NLOS (the DW1000's hint), with misses.
          double rssi = -55.0 - 20.0 * std::log10(std::max(l.truth, 0.5)) + rng_.Normal(1.0);
          double gap;
          if (l.blocked) {
            rssi -= rng_.Uniform(3.0, 10.0);
            gap = rng_.Chance(options_.nlos_hint_probability) ? rng_.Uniform(6.5, 14.0)
                                                              : rng_.Uniform(2.0, 6.0);
          } else if (l.nlos) {
            // The direct path got through a rack, attenuated: sometimes the hint shows.
            rssi -= rng_.Uniform(1.0, 4.0);
            gap = rng_.Chance(options_.ddp_hint_probability) ? rng_.Uniform(6.5, 9.0)
                                                             : rng_.Uniform(1.0, 5.0);
          } else {
            gap = rng_.Chance(options_.false_hint_probability) ? rng_.Uniform(6.5, 9.0)
                                                               : rng_.Uniform(0.5, 4.0);
          }
          range.rssi = rssi;
          range.fp_rssi = rssi - gap;
        }
        epoch.ranges.push_back(std::move(range));
        if (l.nlos) r.nlos_anchors.push_back(anchors[static_cast<size_t>(l.anchor)].id);
        if (l.blocked) r.blocked_anchors.push_back(anchors[static_cast<size_t>(l.anchor)].id);
      }
      r.m = std::move(epoch);
      return;
    }
    case ReportType::kTwr: {
      const double et = TagClockOffset(tag);
      const bool ticks = options_.twr_unit == core::TimeUnit::kDwTicks;
      auto unit = [&](double seconds) { return ticks ? std::round(seconds / kDwTick) : seconds; };
      for (const Link& l : links_) {
        const double ea = anchor_offsets_[static_cast<size_t>(l.anchor)];
        const double tof = l.measured / core::kSpeedOfLight;
        // True reply delays; each device measures intervals on its own clock, (1 + e) times true.
        const double reply_b =
            options_.reply_delay + rng_.Uniform(-1.0, 1.0) * options_.reply_jitter;
        const double reply_a =
            options_.reply_delay_initiator + rng_.Uniform(-1.0, 1.0) * options_.reply_jitter;
        SimReport& r = new_report();
        core::TwrExchange x;
        x.tag = tag;
        x.anchor = anchors[static_cast<size_t>(l.anchor)].id;
        x.t = t;
        x.unit = options_.twr_unit;
        x.ra = unit((1.0 + et) * (2.0 * tof + reply_b));
        x.db = unit((1.0 + ea) * reply_b);
        if (!options_.twr_single_sided) {
          x.rb = unit((1.0 + ea) * (2.0 * tof + reply_a));
          x.da = unit((1.0 + et) * reply_a);
        }
        r.m = std::move(x);
        if (l.nlos) r.nlos_anchors.push_back(anchors[static_cast<size_t>(l.anchor)].id);
        if (l.blocked) r.blocked_anchors.push_back(anchors[static_cast<size_t>(l.anchor)].id);
      }
      return;
    }
    case ReportType::kTdoaArrivals:
    case ReportType::kTdoaPairs: {
      if (links_.size() < 2) return;
      SimReport& r = new_report();
      core::TdoaBlink blink;
      blink.tag = tag;
      blink.t = t;
      blink.seq = seq;
      if (type_ == ReportType::kTdoaArrivals) {
        double tau = std::fmod(t, kTdoaClockWrap);
        if (tau < 0.0) tau += kTdoaClockWrap;
        blink.arrivals.reserve(links_.size());
        for (const Link& l : links_) {
          core::TdoaArrival a;
          a.anchor = anchors[static_cast<size_t>(l.anchor)].id;
          a.toa = tau + l.measured / core::kSpeedOfLight + rng_.Normal(options_.sync_sigma);
          blink.arrivals.push_back(std::move(a));
        }
      } else {
        // Differences to the nearest (serving) anchor, as the second paper forms them.
        size_t ref = 0;
        for (size_t k = 1; k < links_.size(); ++k) {
          if (links_[k].measured < links_[ref].measured) ref = k;
        }
        const double ref_m =
            links_[ref].measured + core::kSpeedOfLight * rng_.Normal(options_.sync_sigma);
        blink.pairs.reserve(links_.size() - 1);
        for (size_t k = 0; k < links_.size(); ++k) {
          if (k == ref) continue;
          core::TdoaPair p;
          p.a = anchors[static_cast<size_t>(links_[ref].anchor)].id;
          p.b = anchors[static_cast<size_t>(links_[k].anchor)].id;
          p.dd =
              links_[k].measured + core::kSpeedOfLight * rng_.Normal(options_.sync_sigma) - ref_m;
          blink.pairs.push_back(std::move(p));
        }
      }
      for (const Link& l : links_) {
        if (l.nlos) r.nlos_anchors.push_back(anchors[static_cast<size_t>(l.anchor)].id);
        if (l.blocked) r.blocked_anchors.push_back(anchors[static_cast<size_t>(l.anchor)].id);
      }
      r.m = std::move(blink);
      return;
    }
  }
}

std::vector<TrajectoryPoint> SamplePath(const std::vector<Vec3>& polyline, double speed,
                                        double rate_hz, double t0) {
  std::vector<TrajectoryPoint> out;
  if (polyline.empty()) return out;
  if (polyline.size() == 1 || !(speed > 0.0) || !(rate_hz > 0.0)) {
    out.push_back({t0, polyline.front(), Vec3::Zero()});
    return out;
  }
  double total = 0.0;
  for (size_t i = 1; i < polyline.size(); ++i) total += (polyline[i] - polyline[i - 1]).norm();
  const double duration = total / speed;
  const double dt = 1.0 / rate_hz;
  size_t seg = 0;
  double seg_start = 0.0;  // arc length at polyline[seg]
  for (long k = 0;; ++k) {
    double tk = static_cast<double>(k) * dt;
    const bool last = tk >= duration;
    if (last) tk = duration;
    const double s = std::min(tk * speed, total);
    // Advance to the segment containing arc length s (skipping zero-length ones).
    while (seg + 2 < polyline.size() &&
           seg_start + (polyline[seg + 1] - polyline[seg]).norm() < s) {
      seg_start += (polyline[seg + 1] - polyline[seg]).norm();
      ++seg;
    }
    const Vec3 d = polyline[seg + 1] - polyline[seg];
    const double len = d.norm();
    const Vec3 dir = len > 0.0 ? Vec3(d / len) : Vec3(Vec3::Zero());
    const double u = len > 0.0 ? std::clamp((s - seg_start) / len, 0.0, 1.0) : 0.0;
    out.push_back({t0 + tk, polyline[seg] + u * d, last ? Vec3(Vec3::Zero()) : Vec3(dir * speed)});
    if (last) break;
  }
  return out;
}

std::vector<TrajectoryPoint> SampleStatic(const Vec3& pos, double duration, double rate_hz,
                                          double t0) {
  std::vector<TrajectoryPoint> out;
  if (!(rate_hz > 0.0) || !(duration > 0.0)) return out;
  const long n = static_cast<long>(std::ceil(duration * rate_hz - 1e-9));
  out.reserve(static_cast<size_t>(n));
  for (long k = 0; k < n; ++k) {
    out.push_back({t0 + static_cast<double>(k) / rate_hz, pos, Vec3::Zero()});
  }
  return out;
}

std::vector<Vec3> AislePath(const core::Aisle& aisle, double z, bool reverse) {
  std::vector<Vec3> out;
  out.reserve(aisle.polyline.size());
  for (const core::Vec2& p : aisle.polyline) out.emplace_back(p.x(), p.y(), z);
  if (reverse) std::reverse(out.begin(), out.end());
  return out;
}

}  // namespace rtls::sim
