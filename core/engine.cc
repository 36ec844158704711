// The Engine: measurement -> epoch -> single-epoch solve (robust) -> tracker / item estimator ->
// zone membership and statistics -> Fix. See engine.h for the contract.
#include "core/engine.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <functional>
#include <limits>
#include <unordered_map>
#include <utility>

#include "core/bounds.h"
#include "core/height_solver.h"
#include "core/lane_constraint.h"
#include "core/ranging.h"
#include "core/site_geometry.h"
#include "core/tdoa_solver.h"
#include "core/toa_solver.h"
#include "core/tracker.h"

namespace rtls::core {
namespace {

// The DW1000's NLOS hint: total received power well above the first path's (about 6 dB or more)
// means the strongest path was not the direct one.
constexpr double kNlosHintDb = 6.0;
// Reference-tag errors kept per zone for the measured statistics (a sliding sample).
constexpr size_t kMeasuredSamples = 20000;

bool Finite(double v) { return std::isfinite(v); }

std::string Field(const char* array, size_t i, const char* member) {
  return std::string(array) + "[" + std::to_string(i) + "]." + member;
}

struct PendingTwr {
  bool open = false;
  bool listed = false;  // in Impl::open_twr
  double t = 0.0;
  double opened = 0.0;  // receive time of its first exchange
  std::vector<int> anchors;
  std::vector<double> distances;
};

// The latest range of a tag to one anchor: a track of a tag that ranges one anchor at a time
// starts from the latest range to each anchor within EngineOptions::range_init_window.
struct RecentRange {
  int anchor = -1;
  double t = 0.0;
  RangeObservation obs;
};

struct TagState {
  std::string id;
  TagKind kind = TagKind::kUnknown;
  const TagInfo* info = nullptr;  // nullptr for tags the site does not list
  bool has_fix = false;
  Fix last;
  // One of the two runs for a tracked tag: 3D for a tag solved in 3D, else 2D at its height.
  std::unique_ptr<Tracker> tracker;
  std::unique_ptr<Tracker3D> tracker3d;
  std::vector<RecentRange> recent;  // one entry per anchor heard, newest range each
  // The tag's common range offset (EngineOptions::range_offset), subtracted from its TOA ranges.
  std::unique_ptr<RangeOffset> offset;
  std::unique_ptr<LaneConstraint> lane;
  std::unique_ptr<ItemEstimator> item;
  PendingTwr twr;
  int zone = -1;  // zone index with hysteresis, -1 outside every zone
};

// The zones' live statistics in buckets of measurement time (1 s, or live_window / 600 when
// longer), a ring of them per zone: memory per zone is the window's buckets, not its fixes (a
// sample a fix held 60 s x 100k fixes/s = 6M samples). Stats are exact to a bucket at the edges.
struct LiveBucket {
  std::int64_t index = std::numeric_limits<std::int64_t>::min();  // floor(t / width)
  int n = 0;
  int outliers = 0;
  double sum_sq = 0.0;
};

struct ZoneState {
  double predicted_rmse = 0.0;
  double predicted_cep95 = 0.0;
  std::deque<double> measured;   // horizontal errors of reference fixes, newest last
  std::vector<LiveBucket> live;  // ring, bucket i at index mod size
};

}  // namespace

GridOptions PredictionGridOptions(const Site& site, const PredictionOptions& prediction,
                                  const std::vector<Vec3>& anchors, const LosIndex& los,
                                  double step) {
  GridOptions grid;
  grid.step = step;
  grid.height = site.tag_height;
  const bool tdoa = site.radio.mode == RadioMode::kTdoa;
  grid.model = tdoa ? BoundModel::kTdoa : BoundModel::kToa;
  grid.sigma = tdoa ? site.radio.tdoa_sigma / std::sqrt(2.0) : site.radio.range_sigma;
  grid.max_range = prediction.max_range;
  grid.usable_anchors = [&site, &anchors, &los, prediction, tdoa](const Vec2& cell,
                                                                  std::vector<Vec3>* usable) {
    for (const Shelf& shelf : site.shelves) {
      if (shelf.height > 0.0 && PointInPolygon(shelf.polygon, cell)) return false;  // a rack
    }
    const Vec3 p(cell.x(), cell.y(), site.tag_height);
    for (const Vec3& a : anchors) {
      if ((a - p).norm() > prediction.max_range) continue;
      if (prediction.line_of_sight && los.Blocked(a, p)) continue;
      usable->push_back(a);
    }
    const size_t keep = static_cast<size_t>(std::max(0, prediction.max_links));
    if (!tdoa && keep > 0 && usable->size() > keep) {
      std::partial_sort(usable->begin(), usable->begin() + static_cast<std::ptrdiff_t>(keep),
                        usable->end(), [&p](const Vec3& a, const Vec3& b) {
                          return (a - p).squaredNorm() < (b - p).squaredNorm();
                        });
      usable->resize(keep);
    }
    return true;
  };
  return grid;
}

struct Engine::Impl {
  Site site;
  EngineOptions options;
  std::unordered_map<std::string, int> anchor_index;
  std::unordered_map<std::string, TagState> tags;
  std::vector<ZoneState> zones;
  // Tags with an open TWR epoch, so that Tick costs the open epochs, not every tag of the site.
  std::vector<TagState*> open_twr;
  bool anchors_allow_3d = false;
  // Every anchor at about one height (ceiling): ranging tags are solved in 3D on the tags' side of
  // the anchors' plane (height_solver.h).
  bool anchors_one_height = false;
  double live_width = 1.0;  // s of measurement time a live bucket holds
  // Scratch buffers, reused so that a steady stream allocates nothing per epoch.
  std::vector<RangeObservation> range_obs;
  std::vector<int> obs_anchor;
  std::vector<ArrivalObservation> arrival_obs;
  std::vector<RangeObservation> recent_obs;
  std::vector<PairObservation> pair_obs;
  LosIndex item_los;  // items' line-of-sight check per link (the racks in the way)
  OnlineCalibration calibration{site.anchors.size(), options.calibration};

  ProximityMonitor proximity;

  Impl(Site s, EngineOptions o)
      : site(std::move(s)), options(std::move(o)), proximity(options.proximity) {
    for (size_t i = 0; i < site.anchors.size(); ++i) {
      anchor_index.emplace(site.anchors[i].id, static_cast<int>(i));
    }
    // 3D needs anchors spread in height: with every anchor on the ceiling the height of a tag is
    // the mirror-ambiguous, badly conditioned direction.
    double zmin = 1e300, zmax = -1e300;
    for (const Anchor& a : site.anchors) {
      zmin = std::min(zmin, a.pos.z());
      zmax = std::max(zmax, a.pos.z());
    }
    anchors_allow_3d = site.anchors.size() >= 5 && zmax - zmin >= 1.5;
    if (!anchors_allow_3d) {
      std::vector<Vec3> pos;
      for (const Anchor& a : site.anchors) pos.push_back(a.pos);
      anchors_one_height = AnchorsAtOneHeight(pos.data(), static_cast<int>(pos.size()),
                                              HeightSolverOptions().max_plane_spread);
    }

    zones.resize(site.zones.size());
    live_width = std::max(1.0, options.live_window / 600.0);
    for (ZoneState& zs : zones) {
      zs.live.resize(static_cast<size_t>(std::ceil(options.live_window / live_width)) + 2);
    }
    std::vector<Vec3> anchor_pos;
    anchor_pos.reserve(site.anchors.size());
    for (const Anchor& a : site.anchors) anchor_pos.push_back(a.pos);
    const LosIndex los(site);
    const GridOptions grid = PredictionGridOptions(site, options.prediction, anchor_pos, los, 1.0);
    for (size_t z = 0; z < site.zones.size(); ++z) {
      const AccuracyGrid g = PredictAccuracyGrid(anchor_pos, site.zones[z].polygon, grid);
      zones[z].predicted_rmse = g.mean_rmse;
      zones[z].predicted_cep95 = g.mean_cep95;
    }
    item_los = LosIndex(site);
    for (const TagInfo& info : site.tags) {
      TagState& state = CreateTag(info.id);
      (void)state;
    }
  }

  TagState& CreateTag(const std::string& id) {
    auto [it, inserted] = tags.try_emplace(id);
    TagState& s = it->second;
    if (!inserted) return s;
    s.id = id;
    s.info = site.FindTag(id);
    s.kind = s.info ? s.info->kind : TagKind::kUnknown;
    s.last.tag = id;
    if (options.tracking &&
        (s.kind == TagKind::kAgv || s.kind == TagKind::kPerson || s.kind == TagKind::kUnknown)) {
      TrackerOptions to = options.tracker;
      to.height = TagHeight(s);
      if (Track3D(s)) {
        s.tracker3d = std::make_unique<Tracker3D>(to);
      } else {
        s.tracker = std::make_unique<Tracker>(to);
      }
      if (options.range_offset) s.offset = std::make_unique<RangeOffset>(options.offset);
      if (s.tracker && s.kind == TagKind::kAgv && !site.aisles.empty() && options.lane_constraint) {
        s.lane = std::make_unique<LaneConstraint>(&site, options.lane);
      }
    }
    if (s.kind == TagKind::kItem) {
      ItemEstimatorOptions io = options.item;
      // A declared height is solved at; without one the dwell solves z (item.level needs it).
      if (s.info && s.info->height) io.height = *s.info->height;
      io.start_height = site.tag_height;
      io.range_sigma = site.radio.range_sigma;
      s.item = std::make_unique<ItemEstimator>(io, &site, &item_los);
    }
    return s;
  }

  double TagHeight(const TagState& s) const {
    return s.info && s.info->height ? *s.info->height : site.tag_height;
  }
  // A tag with a listed height is solved in 2D at it; others in 3D where the anchors allow: spread
  // in height, or (ranges) all at about one height with the tag on one side of them.
  bool Solve3D(const TagState& s) const { return anchors_allow_3d && !(s.info && s.info->height); }
  // Moving tags only: items and reference tags keep the 2D solve at their height they had (their
  // estimators average fixes in x, y).
  bool SolveHeight(const TagState& s) const {
    return anchors_one_height && !(s.info && s.info->height) &&
           (s.kind == TagKind::kAgv || s.kind == TagKind::kPerson || s.kind == TagKind::kUnknown);
  }
  // The tracker's dimension: 3D where the tag's epochs are solved in 3D (TDOA with anchors at one
  // height is solved in 2D, so a TDOA site's tags track in 2D there).
  bool Track3D(const TagState& s) const {
    return Solve3D(s) || (SolveHeight(s) && site.radio.mode == RadioMode::kTwr);
  }
  bool TrackValid(const TagState& s) const {
    return s.tracker ? s.tracker->valid() : s.tracker3d && s.tracker3d->valid();
  }
  double TrackTime(const TagState& s) const {
    return s.tracker ? s.tracker->time() : s.tracker3d ? s.tracker3d->time() : 0.0;
  }

  Status FindTag(const std::string& id, TagState** out) {
    auto it = tags.find(id);
    if (it != tags.end()) {
      *out = &it->second;
      return Status::Ok();
    }
    if (options.strict_tags) {
      return Status::Error("tag: '" + id + "' is not listed in the site (strict_tags)");
    }
    *out = &CreateTag(id);
    return Status::Ok();
  }

  Status AnchorOf(const std::string& id, const std::string& field, int* index) const {
    *index = AnchorIndexOf(id);
    if (*index < 0) return UnknownAnchor(id, field);
    return Status::Ok();
  }
  // The anchor's index, -1 when the site has none of that id. The error's field name is only
  // built on failure: building it for every range cost ~30 % of Push (callgrind).
  int AnchorIndexOf(const std::string& id) const {
    auto it = anchor_index.find(id);
    return it == anchor_index.end() ? -1 : it->second;
  }
  static Status UnknownAnchor(const std::string& id, const std::string& field) {
    return Status::Error(field + ": unknown anchor '" + id + "'");
  }

  // --- Measurements ---

  Status PushRanges(const RangeEpoch& e, double now, EngineOutput* out) {
    if (!Finite(e.t)) return Status::Error("t: expected a finite number");
    range_obs.clear();
    obs_anchor.clear();
    const double sigma = site.radio.range_sigma;
    for (size_t i = 0; i < e.ranges.size(); ++i) {
      const Range& r = e.ranges[i];
      const int a = AnchorIndexOf(r.anchor);
      if (a < 0) return UnknownAnchor(r.anchor, Field("ranges", i, "anchor"));
      if (!Finite(r.d) || r.d < 0.0) {
        return Status::Error(Field("ranges", i, "d") + ": expected a finite distance >= 0");
      }
      if (std::find(obs_anchor.begin(), obs_anchor.end(), a) != obs_anchor.end()) {
        return Status::Error(Field("ranges", i, "anchor") + ": anchor '" + r.anchor +
                             "' appears twice in one epoch");
      }
      if (range_obs.size() >= static_cast<size_t>(kMaxAnchorsPerEpoch)) {
        return Status::Error("ranges: more than " + std::to_string(kMaxAnchorsPerEpoch) +
                             " anchors in one epoch");
      }
      RangeObservation o;
      o.anchor = site.anchors[static_cast<size_t>(a)].pos;
      o.range = r.d - site.anchors[static_cast<size_t>(a)].bias;
      o.sigma = sigma;
      o.nlos_hint = r.rssi && r.fp_rssi && (*r.rssi - *r.fp_rssi) > kNlosHintDb;
      if (r.rssi && r.fp_rssi)
        o.power_gap_db = *r.rssi - *r.fp_rssi;  // graded weight (toa_solver.h)
      range_obs.push_back(o);
      obs_anchor.push_back(a);
    }
    TagState* tag = nullptr;
    if (Status st = FindTag(e.tag, &tag); !st) return st;
    (void)now;
    CorrectOffset(*tag);
    SolveRanges(*tag, e.t, FixSource::kRanges, out);
    return Status::Ok();
  }

  Status PushTwr(const TwrExchange& x, double now, EngineOutput* out) {
    if (!Finite(x.t)) return Status::Error("t: expected a finite number");
    int a = -1;
    if (Status st = AnchorOf(x.anchor, "anchor", &a); !st) return st;
    const TwrRange range =
        ComputeTwrRange(x, options.twr_formula, site.anchors[static_cast<size_t>(a)].bias);
    if (!range.ok()) return range.status;
    TagState* tag = nullptr;
    if (Status st = FindTag(x.tag, &tag); !st) return st;
    PendingTwr& p = tag->twr;
    if (p.open && p.t != x.t) CloseTwr(*tag, out);
    if (!p.open) {
      p.open = true;
      if (!p.listed) {
        p.listed = true;
        open_twr.push_back(tag);
      }
      p.t = x.t;
      p.opened = now;
      p.anchors.clear();
      p.distances.clear();
    }
    auto it = std::find(p.anchors.begin(), p.anchors.end(), a);
    if (it != p.anchors.end()) {
      // A repeated exchange with the same anchor in one epoch: the later one wins.
      p.distances[static_cast<size_t>(it - p.anchors.begin())] = range.distance;
    } else if (p.anchors.size() < static_cast<size_t>(kMaxAnchorsPerEpoch)) {
      p.anchors.push_back(a);
      p.distances.push_back(range.distance);
    }
    return Status::Ok();
  }

  void CloseTwr(TagState& tag, EngineOutput* out) {
    PendingTwr& p = tag.twr;
    if (!p.open) return;
    p.open = false;
    range_obs.clear();
    obs_anchor.clear();
    for (size_t i = 0; i < p.anchors.size(); ++i) {
      RangeObservation o;
      o.anchor = site.anchors[static_cast<size_t>(p.anchors[i])].pos;
      o.range = p.distances[i];
      o.sigma = site.radio.range_sigma;
      range_obs.push_back(o);
      obs_anchor.push_back(p.anchors[i]);
    }
    CorrectOffset(tag);
    SolveRanges(tag, p.t, FixSource::kTwr, out);
  }

  Status PushTdoa(const TdoaBlink& b, EngineOutput* out) {
    if (!Finite(b.t)) return Status::Error("t: expected a finite number");
    if (b.arrivals.empty() == b.pairs.empty()) {
      return Status::Error("arrivals: a tdoa report carries either arrivals or pairs");
    }
    obs_anchor.clear();
    arrival_obs.clear();
    pair_obs.clear();
    const double sigma = site.radio.tdoa_sigma;
    for (size_t i = 0; i < b.arrivals.size(); ++i) {
      const TdoaArrival& r = b.arrivals[i];
      const int a = AnchorIndexOf(r.anchor);
      if (a < 0) return UnknownAnchor(r.anchor, Field("arrivals", i, "anchor"));
      if (!Finite(r.toa))
        return Status::Error(Field("arrivals", i, "toa") + ": expected a finite number");
      if (std::find(obs_anchor.begin(), obs_anchor.end(), a) != obs_anchor.end()) {
        return Status::Error(Field("arrivals", i, "anchor") + ": anchor '" + r.anchor +
                             "' appears twice in one blink");
      }
      if (arrival_obs.size() >= static_cast<size_t>(kMaxAnchorsPerEpoch)) {
        return Status::Error("arrivals: more than " + std::to_string(kMaxAnchorsPerEpoch) +
                             " anchors in one blink");
      }
      const Anchor& anchor = site.anchors[static_cast<size_t>(a)];
      ArrivalObservation o;
      o.anchor = anchor.pos;
      o.toa = r.toa - anchor.bias / kSpeedOfLight;
      // The site's tdoa_sigma is one difference's; each of its two arrivals carries 1/sqrt(2).
      o.sigma = sigma / std::sqrt(2.0);
      arrival_obs.push_back(o);
      obs_anchor.push_back(a);
    }
    for (size_t i = 0; i < b.pairs.size(); ++i) {
      const TdoaPair& r = b.pairs[i];
      const int a = AnchorIndexOf(r.a);
      if (a < 0) return UnknownAnchor(r.a, Field("pairs", i, "a"));
      const int c = AnchorIndexOf(r.b);
      if (c < 0) return UnknownAnchor(r.b, Field("pairs", i, "b"));
      if (a == c) return Status::Error(Field("pairs", i, "b") + ": the same anchor as a");
      if (!Finite(r.dd))
        return Status::Error(Field("pairs", i, "dd") + ": expected a finite number");
      if (pair_obs.size() >= static_cast<size_t>(kMaxAnchorsPerEpoch)) {
        return Status::Error("pairs: more than " + std::to_string(kMaxAnchorsPerEpoch) +
                             " pairs in one blink");
      }
      const Anchor& aa = site.anchors[static_cast<size_t>(a)];
      const Anchor& ab = site.anchors[static_cast<size_t>(c)];
      PairObservation o;
      o.a = aa.pos;
      o.b = ab.pos;
      o.dd = r.dd - (ab.bias - aa.bias);
      o.sigma = sigma;
      pair_obs.push_back(o);
      // A pair's rejection names its second anchor, the one whose range the difference adds.
      obs_anchor.push_back(c);
    }
    TagState* tag = nullptr;
    if (Status st = FindTag(b.tag, &tag); !st) return st;

    const bool three_d = Solve3D(*tag);
    const double height = TagHeight(*tag);
    const Vec3* initial = InitialGuess(*tag, b.t);
    Solution sol;
    if (!arrival_obs.empty()) {
      const int n = static_cast<int>(arrival_obs.size());
      sol = three_d ? SolveTdoaArrivals3D(arrival_obs.data(), n, options.solver, initial)
                    : SolveTdoaArrivals2D(arrival_obs.data(), n, height, options.solver, initial);
      if (three_d && sol.status == SolveStatus::kDegenerateGeometry) {
        sol = SolveTdoaArrivals2D(arrival_obs.data(), n, height, options.solver, initial);
      }
    } else {
      const int n = static_cast<int>(pair_obs.size());
      sol = three_d ? SolveTdoaPairs3D(pair_obs.data(), n, options.solver, initial)
                    : SolveTdoaPairs2D(pair_obs.data(), n, height, options.solver, initial);
      if (three_d && sol.status == SolveStatus::kDegenerateGeometry) {
        sol = SolveTdoaPairs2D(pair_obs.data(), n, height, options.solver, initial);
      }
    }
    // TDOA has no ranges to keep a track alive with: without a solution there is nothing to add.
    Publish(*tag, b.t, FixSource::kTdoa, sol, /*range_fallback=*/false, out);
    return Status::Ok();
  }

  // The tracker's prediction seeds the solver: it saves the linear start and keeps the solution on
  // the right branch where the geometry is ambiguous.
  const Vec3* InitialGuess(const TagState& tag, double t) {
    if (!TrackValid(tag) || t < TrackTime(tag) || t - TrackTime(tag) > 0.5) return nullptr;
    guess_ = tag.tracker ? tag.tracker->PositionAt(t) : tag.tracker3d->PositionAt(t);
    return &guess_;
  }
  Vec3 guess_ = Vec3::Zero();

  // One epoch of ranges in range_obs: solved in 3D, at one height's side, or in 2D.
  Solution SolveEpoch(const TagState& tag, double t, const RangeObservation* obs, int n) {
    // An item's fix is solved at its dwell's height (its level), not at the site's tag height.
    const double height = tag.item ? tag.item->SolveHeight() : TagHeight(tag);
    const Vec3* initial = InitialGuess(tag, t);
    Solution sol;
    if (Solve3D(tag)) {
      sol = SolveToa3D(obs, n, options.solver, initial);
    } else if (SolveHeight(tag)) {
      HeightSolverOptions ho;
      ho.tags_above = site.tags_above_anchors;
      ho.prior_z = height;
      ho.prior_sigma = options.height_prior_sigma;
      sol = SolveToaHeight(obs, n, options.solver, ho, initial);
    } else {
      return SolveToa2D(obs, n, height, options.solver, initial);
    }
    if (sol.status == SolveStatus::kDegenerateGeometry) {
      sol = SolveToa2D(obs, n, height, options.solver, initial);
    }
    return sol;
  }

  // Keeps the newest range to each anchor (for starting a track from one-anchor reports).
  void RememberRanges(TagState& tag, double t) {
    if (!tag.tracker && !tag.tracker3d) return;
    for (size_t i = 0; i < range_obs.size(); ++i) {
      auto it = std::find_if(tag.recent.begin(), tag.recent.end(),
                             [&](const RecentRange& r) { return r.anchor == obs_anchor[i]; });
      if (it == tag.recent.end()) it = tag.recent.insert(tag.recent.end(), RecentRange());
      if (it->anchor >= 0 && it->t > t) continue;  // an older report arriving late
      it->anchor = obs_anchor[i];
      it->t = t;
      it->obs = range_obs[i];
    }
  }

  // A fix from the newest range to each anchor within range_init_window before t: what starts
  // the track of a tag that ranges one anchor at a time (no epoch has enough ranges).
  Solution SolveRecent(const TagState& tag, double t) {
    recent_obs.clear();
    for (const RecentRange& r : tag.recent) {
      if (r.anchor < 0 || r.t > t || t - r.t > options.range_init_window) continue;
      if (recent_obs.size() >= static_cast<size_t>(kMaxAnchorsPerEpoch)) break;
      recent_obs.push_back(r.obs);
    }
    return SolveEpoch(tag, t, recent_obs.data(), static_cast<int>(recent_obs.size()));
  }

  // The tag's learned common range offset off this epoch's ranges (range_obs).
  void CorrectOffset(const TagState& tag) {
    if (!tag.offset) return;
    for (RangeObservation& o : range_obs) o.range -= tag.offset->value();
  }

  // Reference tags teach the online calibration their ranges' errors (range_obs is site-bias
  // corrected already); with calibration.apply every tag's ranges lose the learnt biases.
  void Calibrate(const TagState& tag, double t) {
    if (tag.kind == TagKind::kReference && tag.info != nullptr && tag.info->pos) {
      for (size_t i = 0; i < range_obs.size(); ++i) {
        const double truth = (range_obs[i].anchor - *tag.info->pos).norm();
        calibration.Observe(obs_anchor[i], range_obs[i].range - truth, t);
      }
    }
    if (!options.calibration.apply) return;
    for (size_t i = 0; i < range_obs.size(); ++i) {
      range_obs[i].range -= calibration.Correction(obs_anchor[i]);
    }
  }

  void SolveRanges(TagState& tag, double t, FixSource source, EngineOutput* out) {
    Calibrate(tag, t);
    const int n = static_cast<int>(range_obs.size());
    const Solution sol = SolveEpoch(tag, t, range_obs.data(), n);
    RememberRanges(tag, t);
    // The epoch's own fit teaches the offset (for the next epochs; this one is solved already).
    if (tag.offset && sol.ok()) {
      tag.offset->ObserveFit(range_obs.data(), n, sol.rejected, sol.pos,
                             sol.cov(2, 2) > 0.0 ? 3 : 2);
    }
    if (tag.item) {
      // Items: the estimator first, so that the fix (live feed, store, zone events) carries the
      // dwell's estimate at once while the item stands, and the single-epoch fix while it moves.
      const ItemEstimator::State st =
          tag.item->Push(t, sol, range_obs.data(), n, obs_anchor.data());
      if (st != ItemEstimator::State::kMoving && tag.item->has_estimate()) {
        // The dwell's estimate stands even when this epoch's own solve failed.
        Solution dwell = sol;
        dwell.status = SolveStatus::kOk;
        dwell.pos = tag.item->position();
        dwell.cov = tag.item->covariance();
        Publish(tag, t, source, dwell, /*range_fallback=*/true, out);
        return;
      }
    }
    Publish(tag, t, source, sol, /*range_fallback=*/true, out);
  }

  // --- Fix ---

  void Publish(TagState& tag, double t, FixSource source, const Solution& sol, bool range_fallback,
               EngineOutput* out) {
    Fix fix;
    fix.tag = tag.id;
    fix.t = t;
    fix.source = source;
    fix.anchors = sol.used;
    fix.residual = sol.residual_rms;
    for (size_t i = 0; i < obs_anchor.size() && i < static_cast<size_t>(kMaxAnchorsPerEpoch); ++i) {
      if (sol.rejected & (1u << i)) {
        fix.rejected.push_back(site.anchors[static_cast<size_t>(obs_anchor[i])].id);
      }
    }
    bool have = false;
    if (tag.tracker) {
      if (!Track(*tag.tracker, tag, t, sol, range_fallback, &fix, &have)) return;
    } else if (tag.tracker3d) {
      if (!Track(*tag.tracker3d, tag, t, sol, range_fallback, &fix, &have)) return;
    }
    if (!have && sol.ok()) {
      fix.pos = sol.pos;
      fix.cov = sol.cov;
      fix.filtered = false;
      have = true;
    }
    if (!have) return;
    if (tag.item) {
      fix.item_state = ItemStateName(tag.item->state());
      fix.item_level = tag.item->level();
    }

    const Vec2 xy = fix.pos.head<2>();
    if (const Zone* z = ZoneAt(site, xy)) fix.zone = z->id;
    UpdateZoneMembership(tag, fix, out);
    RecordStats(tag, fix, sol);
    UpdateProximity(tag, fix, out);
    tag.last = fix;
    tag.has_fix = true;
    out->fixes.push_back(std::move(fix));
  }

  // The tracker's part of Publish: the fix, or the ranges one by one where the epoch has too few
  // for a fix (a track not yet running starts from the recent ranges of every anchor). Sets *have
  // with the track's state in *fix; false: nothing to publish (every range gated).
  template <int kDim>
  bool Track(KalmanTracker<kDim>& tr, TagState& tag, double t, const Solution& sol,
             bool range_fallback, Fix* fix, bool* have) {
    TrackUpdate u = TrackUpdate::kNotInitialized;
    if (sol.ok()) {
      Vec3 pos = sol.pos;
      Mat3 cov = sol.cov;
      if (kDim == 3 && !(cov(2, 2) > 0.0)) {
        // A 2D fallback fix in a 3D track: its height says little (the tag's or the track's).
        if (tr.valid() && t >= tr.time()) pos.z() = tr.PositionAt(t).z();
        const double s = std::max(options.height_prior_sigma, 0.5);
        cov(2, 2) = s * s;
      }
      u = tr.UpdateFix(t, pos, cov);
    } else if (range_fallback && !tr.valid()) {
      const Solution start = SolveRecent(tag, t);
      if (!start.ok()) return false;
      Vec3 pos = start.pos;
      Mat3 cov = start.cov;
      if (kDim == 3 && !(cov(2, 2) > 0.0)) {
        const double s = std::max(options.height_prior_sigma, 0.5);
        cov(2, 2) = s * s;
      }
      u = tr.UpdateFix(t, pos, cov);
      fix->anchors = start.used;
      fix->residual = start.residual_rms;
    } else if (range_fallback && tr.valid() && t >= tr.time()) {
      // Too few anchors for a fix: the ranges still correct the track one by one.
      int used = 0;
      for (const RangeObservation& o : range_obs) {
        const double sigma = o.nlos_hint ? o.sigma * kNlosHintSigmaFactor : o.sigma;
        if (Applied(tr.UpdateRange(t, o.anchor, o.range, sigma))) ++used;
      }
      // Every range gated: nothing was measured, and a bare prediction is no fix.
      if (used == 0) return false;
      u = TrackUpdate::kAccepted;
      fix->anchors = used;
      fix->residual = 0.0;
    }
    if constexpr (kDim == 2) {
      if (u == TrackUpdate::kInitialized && tag.lane) tag.lane->Reset();
      if (Applied(u) && tag.lane) tag.lane->Apply(t, &tr);
    }
    if (tr.valid() && std::abs(tr.time() - t) < 1e-9 && u != TrackUpdate::kOutOfOrder) {
      fix->pos = tr.position();
      fix->cov = tr.position_covariance();
      fix->filtered = true;
      *have = true;
    }
    return true;
  }

  // The tag's velocity for the proximity's time to contact: its track's, else from its last fix
  // (a pushed position), else none.
  Vec2 VelocityOf(const TagState& tag, const Fix& fix) const {
    if (tag.tracker && tag.tracker->valid()) return tag.tracker->velocity().head<2>();
    if (tag.tracker3d && tag.tracker3d->valid()) return tag.tracker3d->velocity().head<2>();
    const double dt = fix.t - tag.last.t;
    if (tag.has_fix && dt > 1e-3 && dt <= proximity.options().timeout) {
      return (fix.pos - tag.last.pos).head<2>() / dt;
    }
    return Vec2::Zero();
  }

  void UpdateProximity(const TagState& tag, const Fix& fix, EngineOutput* out) {
    if (!proximity.enabled()) return;
    proximity.Update(tag.id, tag.kind, fix.t, fix.pos.head<2>(), VelocityOf(tag, fix),
                     &out->proximity);
  }

  // A position computed elsewhere: a fix as it is (no solver, no tracker), with the zones and the
  // proximity of every other fix.
  Status PushPosition(const PositionReport& p, EngineOutput* out) {
    if (!Finite(p.t)) return Status::Error("t: expected a finite number");
    if (!Finite(p.x) || !Finite(p.y) || !Finite(p.z))
      return Status::Error("position: expected finite coordinates");
    if (p.accuracy && (!Finite(*p.accuracy) || *p.accuracy < 0.0))
      return Status::Error("accuracy: expected a finite number >= 0");
    TagState* tag = nullptr;
    if (Status st = FindTag(p.tag, &tag); !st) return st;
    Fix fix;
    fix.tag = tag->id;
    fix.t = p.t;
    fix.pos = Vec3(p.x, p.y, p.z);
    const double var = p.accuracy ? *p.accuracy * *p.accuracy : 0.0;
    fix.cov(0, 0) = var;
    fix.cov(1, 1) = var;
    fix.source = FixSource::kPosition;
    if (const Zone* z = ZoneAt(site, fix.pos.head<2>())) fix.zone = z->id;
    UpdateZoneMembership(*tag, fix, out);
    UpdateProximity(*tag, fix, out);
    tag->last = fix;
    tag->has_fix = true;
    out->fixes.push_back(std::move(fix));
    return Status::Ok();
  }

  void Resume(const Fix& last) {
    if (!Finite(last.t) || !last.pos.allFinite()) return;
    if (options.strict_tags && tags.find(last.tag) == tags.end()) return;
    TagState& tag = CreateTag(last.tag);
    // The track restarts at the fix. A covariance that is not positive definite (a pushed
    // position's, or zz = 0 for a fix at a known height in a 3D track) gets a plain one.
    Mat3 cov = last.cov;
    const double xy_det = cov(0, 0) * cov(1, 1) - cov(0, 1) * cov(1, 0);
    if (!(cov(0, 0) > 0.0 && cov(1, 1) > 0.0 && xy_det > 0.0) || !cov.allFinite()) {
      cov = Mat3::Zero();
      cov(0, 0) = cov(1, 1) = 0.25;
    }
    if (!(cov(2, 2) > 0.0)) {
      const double s = std::max(options.height_prior_sigma, 0.5);
      cov(2, 2) = s * s;
    }
    if (tag.tracker) {
      tag.tracker->Reset();
      tag.tracker->UpdateFix(last.t, last.pos, cov);
    } else if (tag.tracker3d) {
      tag.tracker3d->Reset();
      tag.tracker3d->UpdateFix(last.t, last.pos, cov);
    }
    if (tag.lane) tag.lane->Reset();
    tag.zone = -1;
    for (size_t i = 0; i < site.zones.size(); ++i) {
      if (!last.zone.empty() && site.zones[i].id == last.zone) tag.zone = static_cast<int>(i);
    }
    tag.last = last;
    tag.has_fix = true;
  }

  void UpdateZoneMembership(TagState& tag, const Fix& fix, EngineOutput* out) {
    const Vec2 xy = fix.pos.head<2>();
    const double margin = options.zone_margin;
    if (tag.zone >= 0) {
      const Zone& z = site.zones[static_cast<size_t>(tag.zone)];
      if (ZoneSignedDistance(z, xy) >= -margin) return;  // still in (or within the margin)
      out->events.push_back({tag.id, z.id, false, fix.t});
      tag.zone = -1;
    }
    for (size_t i = 0; i < site.zones.size(); ++i) {
      if (ZoneSignedDistance(site.zones[i], xy) > margin) {
        tag.zone = static_cast<int>(i);
        out->events.push_back({tag.id, site.zones[i].id, true, fix.t});
        return;
      }
    }
  }

  void RecordStats(const TagState& tag, const Fix& fix, const Solution& sol) {
    const Vec2 xy = fix.pos.head<2>();
    // Measured: a reference tag's error against its surveyed point, in the zone of that point.
    if (tag.kind == TagKind::kReference && tag.info && tag.info->pos) {
      const Vec2 truth = tag.info->pos->head<2>();
      if (const Zone* z = ZoneAt(site, truth)) {
        ZoneState& zs = zones[static_cast<size_t>(z - site.zones.data())];
        zs.measured.push_back((xy - truth).norm());
        if (zs.measured.size() > kMeasuredSamples) zs.measured.pop_front();
      }
    }
    if (const Zone* z = ZoneAt(site, xy)) {
      ZoneState& zs = zones[static_cast<size_t>(z - site.zones.data())];
      const std::int64_t index = static_cast<std::int64_t>(std::floor(fix.t / live_width));
      const std::int64_t size = static_cast<std::int64_t>(zs.live.size());
      LiveBucket& b = zs.live[static_cast<size_t>(((index % size) + size) % size)];
      if (b.index != index) {
        if (b.index > index) return;  // older than the ring holds: outside every window
        b = LiveBucket();
        b.index = index;
      }
      ++b.n;
      b.sum_sq += sol.residual_rms * sol.residual_rms;
      if (sol.rejected != 0) ++b.outliers;
    }
  }
};

Engine::Engine(Site site, EngineOptions options)
    : impl_(std::make_unique<Impl>(std::move(site), std::move(options))) {}
Engine::~Engine() = default;

Status Engine::Push(const Measurement& m, double now, EngineOutput* out) {
  if (const auto* r = std::get_if<RangeEpoch>(&m)) return impl_->PushRanges(*r, now, out);
  if (const auto* x = std::get_if<TwrExchange>(&m)) return impl_->PushTwr(*x, now, out);
  if (const auto* b = std::get_if<TdoaBlink>(&m)) return impl_->PushTdoa(*b, out);
  return impl_->PushPosition(std::get<PositionReport>(m), out);
}

void Engine::Tick(double now, EngineOutput* out) {
  std::vector<TagState*>& open = impl_->open_twr;
  size_t kept = 0;
  for (TagState* tag : open) {
    if (tag->twr.open && now - tag->twr.opened >= impl_->options.twr_window) {
      impl_->CloseTwr(*tag, out);
    }
    if (tag->twr.open) {
      open[kept++] = tag;
    } else {
      tag->twr.listed = false;
    }
  }
  open.resize(kept);
}

void Engine::Flush(EngineOutput* out) {
  for (TagState* tag : impl_->open_twr) {
    impl_->CloseTwr(*tag, out);
    tag->twr.listed = false;
  }
  impl_->open_twr.clear();
}

const Site& Engine::site() const { return impl_->site; }

std::vector<AnchorBiasEstimate> Engine::Calibration() const {
  std::vector<AnchorBiasEstimate> out;
  for (size_t j = 0; j < impl_->site.anchors.size(); ++j) {
    out.push_back(impl_->calibration.Estimate(static_cast<int>(j)));
  }
  return out;
}

void Engine::Resume(const Fix& last) { impl_->Resume(last); }

void Engine::CarryOver(const Engine& previous) {
  const Site& before = previous.impl_->site;
  for (size_t j = 0; j < impl_->site.anchors.size(); ++j) {
    const Anchor& a = impl_->site.anchors[j];
    const int old = before.AnchorIndex(a.id);
    if (old < 0) continue;
    const Anchor& was = before.anchors[static_cast<size_t>(old)];
    if (was.pos == a.pos && was.bias == a.bias) {
      impl_->calibration.CarryFrom(previous.impl_->calibration, old, static_cast<int>(j));
    }
  }
}
const OnlineCalibration& Engine::online_calibration() const { return impl_->calibration; }

std::vector<SavedAnchorCalibration> Engine::SaveCalibration() const {
  std::vector<SavedAnchorCalibration> out;
  for (size_t j = 0; j < impl_->site.anchors.size(); ++j) {
    const Anchor& a = impl_->site.anchors[j];
    SavedAnchorCalibration s;
    s.anchor = a.id;
    s.x = a.pos.x();
    s.y = a.pos.y();
    s.z = a.pos.z();
    s.site_bias = a.bias;
    s.state = impl_->calibration.State(static_cast<int>(j));
    if (s.state.samples > 0 || s.state.gated > 0) out.push_back(std::move(s));
  }
  return out;
}

int Engine::RestoreCalibration(const std::vector<SavedAnchorCalibration>& saved) {
  int restored = 0;
  for (const SavedAnchorCalibration& s : saved) {
    const int j = impl_->site.AnchorIndex(s.anchor);
    if (j < 0) continue;
    const Anchor& a = impl_->site.anchors[static_cast<size_t>(j)];
    if (a.pos != Vec3(s.x, s.y, s.z) || a.bias != s.site_bias) continue;
    if (impl_->calibration.Restore(j, s.state)) ++restored;
  }
  return restored;
}

const EngineOptions& Engine::options() const { return impl_->options; }

std::vector<Fix> Engine::Latest() const {
  std::vector<Fix> fixes;
  fixes.reserve(impl_->tags.size());
  for (const auto& [id, tag] : impl_->tags) {
    if (tag.has_fix) fixes.push_back(tag.last);
  }
  std::sort(fixes.begin(), fixes.end(), [](const Fix& a, const Fix& b) { return a.tag < b.tag; });
  return fixes;
}

const Fix* Engine::Latest(const std::string& tag) const {
  auto it = impl_->tags.find(tag);
  return it != impl_->tags.end() && it->second.has_fix ? &it->second.last : nullptr;
}

TagKind Engine::KindOf(const std::string& tag) const {
  auto it = impl_->tags.find(tag);
  return it != impl_->tags.end() ? it->second.kind : TagKind::kUnknown;
}

std::vector<std::string> Engine::Tags() const {
  std::vector<std::string> ids;
  ids.reserve(impl_->tags.size());
  for (const auto& [id, tag] : impl_->tags) ids.push_back(id);
  std::sort(ids.begin(), ids.end());
  return ids;
}

std::optional<ItemEstimate> Engine::Item(const std::string& tag) const {
  auto it = impl_->tags.find(tag);
  if (it == impl_->tags.end() || !it->second.item) return std::nullopt;
  return it->second.item->Estimate();
}

ZoneStats Engine::Stats(const std::string& zone_id, double t_now) const {
  ZoneStats stats;
  for (size_t i = 0; i < impl_->site.zones.size(); ++i) {
    if (impl_->site.zones[i].id != zone_id) continue;
    const ZoneState& zs = impl_->zones[i];
    stats.predicted_rmse = zs.predicted_rmse;
    stats.predicted_cep95 = zs.predicted_cep95;
    stats.measured = ComputeErrorStats(std::vector<double>(zs.measured.begin(), zs.measured.end()));
    const double window = impl_->options.live_window;
    int n = 0, outliers = 0;
    double sum_sq = 0.0;
    const double width = impl_->live_width;
    const auto first = static_cast<std::int64_t>(std::floor((t_now - window) / width));
    const auto last = static_cast<std::int64_t>(std::floor(t_now / width));
    for (const LiveBucket& b : zs.live) {
      if (b.index < first || b.index > last) continue;
      n += b.n;
      sum_sq += b.sum_sq;
      outliers += b.outliers;
    }
    if (n > 0) {
      stats.fixes_per_s = n / window;
      stats.residual_rms = std::sqrt(sum_sq / n);
      stats.outlier_share = static_cast<double>(outliers) / n;
    }
    break;
  }
  return stats;
}

}  // namespace rtls::core
