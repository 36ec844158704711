#include "sim/item_scenario.h"

#include <algorithm>
#include <cmath>
#include <functional>
#include <unordered_map>
#include <variant>

#include "core/item_estimate.h"
#include "core/item_estimator.h"
#include "core/site_geometry.h"
#include "core/toa_solver.h"
#include "sim/simulator.h"

namespace rtls::sim {
namespace {

struct ItemTrack {
  bool moving = false;
  double rest_since = 0.0;     // truth: set down at (conservative: its last report moving)
  double last_rest_t = 0.0;    // truth: last report at rest
  double last_moving_t = 0.0;  // truth: last report moving
  int move = -1;               // index into result.moves of its latest move
  std::string prev_state;      // the estimate's state at the previous report
};

double MinLevelGap(const core::Shelf& shelf) {
  double gap = 1e300;
  for (size_t k = 1; k < shelf.levels.size(); ++k)
    gap = std::min(gap, shelf.levels[k] - shelf.levels[k - 1]);
  return gap;
}

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t i = std::min(v.size() - 1, static_cast<size_t>(q * static_cast<double>(v.size())));
  return v[i];
}

}  // namespace

void AddShelfLevels(core::Site* site, double step) {
  for (core::Shelf& s : site->shelves) {
    if (!s.levels.empty() || !(step > 0.0)) continue;
    // A level holds a pallet: the top one still has half a metre under the shelf's top.
    for (double h = 0.0; h + 0.5 <= s.height; h += step) s.levels.push_back(h);
  }
}

ItemScenarioResult RunItemScenario(const core::Site& site_in, const ItemScenarioOptions& options) {
  ItemScenarioResult res;
  core::Site site = site_in;
  if (options.declare_heights) {
    for (core::TagInfo& t : site.tags) {
      if (t.kind != core::TagKind::kItem || t.height) continue;
      const auto k = static_cast<int>(std::hash<std::string>()(t.id) % 4);
      t.height = 1.2 * k + options.level_offset;
    }
  }
  std::vector<std::string> items;
  for (const core::TagInfo& t : site.tags) {
    if (t.kind != core::TagKind::kItem) continue;
    if (options.items >= 0 && static_cast<int>(items.size()) >= options.items) break;
    items.push_back(t.id);
  }
  res.items = static_cast<int>(items.size());
  if (items.empty()) return res;

  SimOptions so;
  so.seed = options.seed;
  so.duration = options.duration;
  so.rate_hz = options.rate_hz;
  so.item_rate_hz = options.rate_hz;
  so.tags = items;
  so.measure.max_links = options.max_links;
  const double share = std::clamp(options.moved_share, 0.0, 0.99);
  so.motion.item_move_rate = share > 0.0 ? -std::log(1.0 - share) / options.duration : 0.0;
  so.motion.item_level_offset = options.declare_heights ? -1.0 : options.level_offset;
  Simulator sim(site, so);
  core::Engine engine(site, options.engine);
  const double shelf_distance = options.engine.item.shelf_max_distance;
  const double tolerance = options.engine.item.level_tolerance;

  std::unordered_map<std::string, ItemTrack> tracks;
  std::vector<double> rest_err, base_err;
  std::unordered_map<std::string, core::Vec3> anchor_pos;
  for (const core::Anchor& a : site.anchors) anchor_pos[a.id] = a.pos;
  core::SolverOptions plain;
  plain.rejection = core::OutlierRejection::kNone;
  std::vector<core::RangeObservation> obs;
  std::unordered_map<std::string, double> item_worst;
  std::unordered_map<std::string, std::vector<std::pair<std::string, double>>> enters;
  double sum_z2 = 0.0;
  int shelf_ok = 0, level_ok = 0;
  int links = 0, nlos_links = 0;
  std::vector<SimReport> reports;
  core::EngineOutput out;
  const double step = 0.1;
  for (double t = step; t <= options.duration + step; t += step) {
    reports.clear();
    sim.Step(t, &reports);
    for (const SimReport& r : reports) {
      out.fixes.clear();
      out.events.clear();
      if (!engine.Push(r.m, r.t, &out)) continue;
      ++res.reports;
      if (const auto* e = std::get_if<core::RangeEpoch>(&r.m)) {
        links += static_cast<int>(e->ranges.size());
        nlos_links += static_cast<int>(r.nlos_anchors.size());
      }
      ItemTrack& tr = tracks[r.tag];
      for (const core::ZoneEvent& ev : out.events) {
        if (ev.enter) enters[ev.tag].emplace_back(ev.zone, ev.t);
      }
      const bool truth_moving = r.true_vel.norm() > 1e-9;
      const core::Vec2 truth = r.true_pos.head<2>();
      if (truth_moving && !tr.moving) {
        ItemMove m;
        m.tag = r.tag;
        m.start = tr.last_rest_t;
        if (const core::Zone* z = core::ZoneAt(site, truth)) m.from_zone = z->id;
        res.moves.push_back(m);
        tr.move = static_cast<int>(res.moves.size()) - 1;
        tr.moving = true;
      } else if (!truth_moving && tr.moving) {
        ItemMove& m = res.moves[static_cast<size_t>(tr.move)];
        m.stop = tr.last_moving_t;
        if (const core::Zone* z = core::ZoneAt(site, truth)) m.to_zone = z->id;
        tr.moving = false;
        tr.rest_since = tr.last_moving_t;
      }
      (truth_moving ? tr.last_moving_t : tr.last_rest_t) = r.t;

      const std::optional<core::ItemEstimate> est = engine.Item(r.tag);
      if (!est) {
        ++res.missing_item;
        continue;
      }
      const bool est_moving = est->state == "moving";
      if (tr.move >= 0) {
        ItemMove& m = res.moves[static_cast<size_t>(tr.move)];
        if (m.flagged < 0.0 && est_moving) m.flagged = r.t;
        if (m.stop >= 0.0 && m.placed < 0.0 && !truth_moving && !est_moving &&
            (est->pos.head<2>() - truth).norm() <= options.placed_within) {
          m.placed = r.t;
        }
      }
      // A flag raised while the truth stands and no move of its own is pending.
      const bool pending = tr.move >= 0 && res.moves[static_cast<size_t>(tr.move)].flagged < 0.0;
      if (est_moving && tr.prev_state != "moving" && !truth_moving &&
          !(tr.move >= 0 && r.t - res.moves[static_cast<size_t>(tr.move)].stop < 2.0) && !pending) {
        ++res.false_moves;
        res.false_flags.emplace_back(r.tag, r.t);
      }
      tr.prev_state = est->state;

      if (truth_moving || r.t - tr.rest_since < options.settled_after) continue;
      const double err = (est->pos.head<2>() - truth).norm();
      rest_err.push_back(err);
      if (const auto* e = std::get_if<core::RangeEpoch>(&r.m)) {
        obs.clear();
        for (const core::Range& g : e->ranges) {
          const auto a = anchor_pos.find(g.anchor);
          if (a == anchor_pos.end()) continue;
          core::RangeObservation o;
          o.anchor = a->second;
          o.range = g.d;
          o.sigma = site.radio.range_sigma;
          obs.push_back(o);
        }
        const core::Solution gn =
            core::SolveToa2D(obs.data(), static_cast<int>(obs.size()), r.true_pos.z(), plain);
        if (gn.ok()) base_err.push_back((gn.pos.head<2>() - truth).norm());
      }
      double& worst = item_worst[r.tag];
      worst = std::max(worst, err);
      sum_z2 += (est->pos.z() - r.true_pos.z()) * (est->pos.z() - r.true_pos.z());
      const core::ShelfProximity near = core::NearestShelf(site, truth);
      const bool on = near.shelf != nullptr && near.distance <= shelf_distance;
      const std::string shelf = on ? near.shelf->id : std::string();
      if (est->shelf == shelf) ++shelf_ok;
      if (on && !near.shelf->levels.empty() && MinLevelGap(*near.shelf) >= 0.4) {
        ++res.level_samples;
        if (est->level == core::ShelfLevel(*near.shelf, r.true_pos.z(), tolerance)) ++level_ok;
      }
    }
  }

  res.worst_items.assign(item_worst.begin(), item_worst.end());
  std::sort(res.worst_items.begin(), res.worst_items.end(), [](const auto& a, const auto& b) {
    return a.second > b.second || (a.second == b.second && a.first < b.first);
  });
  res.rest_samples = static_cast<int>(rest_err.size());
  if (!rest_err.empty()) {
    double s2 = 0.0;
    for (double e : rest_err) s2 += e * e;
    res.rest_rmse = std::sqrt(s2 / static_cast<double>(rest_err.size()));
    res.rest_rmse_z = std::sqrt(sum_z2 / static_cast<double>(rest_err.size()));
    res.rest_p95 = Quantile(rest_err, 0.95);
    res.rest_max = *std::max_element(rest_err.begin(), rest_err.end());
    res.shelf_right = static_cast<double>(shelf_ok) / static_cast<double>(rest_err.size());
  }
  res.baseline_samples = static_cast<int>(base_err.size());
  if (!base_err.empty()) {
    double s2 = 0.0;
    for (double e : base_err) s2 += e * e;
    res.baseline_rmse = std::sqrt(s2 / static_cast<double>(base_err.size()));
    res.baseline_p95 = Quantile(base_err, 0.95);
  }
  if (res.level_samples > 0) res.level_right = static_cast<double>(level_ok) / res.level_samples;
  res.nlos_share = links > 0 ? static_cast<double>(nlos_links) / links : 0.0;

  // The end of the run: each item at rest long enough, once.
  double end_s2 = 0.0;
  int end_shelf = 0, end_level = 0, end_level_n = 0;
  for (const TruthState& ts : sim.truth()) {
    const ItemTrack& tr = tracks[ts.tag];
    if (ts.moving || tr.moving || ts.t - tr.rest_since < options.settled_after) continue;
    const std::optional<core::ItemEstimate> est = engine.Item(ts.tag);
    if (!est) continue;
    ++res.end_items;
    end_s2 += (est->pos.head<2>() - ts.pos.head<2>()).squaredNorm();
    const core::ShelfProximity near = core::NearestShelf(site, ts.pos.head<2>());
    const bool on = near.shelf != nullptr && near.distance <= shelf_distance;
    if (est->shelf == (on ? near.shelf->id : std::string())) ++end_shelf;
    if (on && !near.shelf->levels.empty() && MinLevelGap(*near.shelf) >= 0.4) {
      ++end_level_n;
      if (est->level == core::ShelfLevel(*near.shelf, ts.pos.z(), tolerance)) ++end_level;
    }
  }
  if (res.end_items > 0) {
    res.end_rmse = std::sqrt(end_s2 / res.end_items);
    res.end_shelf_right = static_cast<double>(end_shelf) / res.end_items;
  }
  if (end_level_n > 0) res.end_level_right = static_cast<double>(end_level) / end_level_n;

  for (ItemMove& m : res.moves) {
    for (const auto& [zone, t] : enters[m.tag]) {
      if (zone == m.to_zone && t >= m.start) m.zone_event = true;
    }
  }
  for (const ItemMove& m : res.moves) {
    if (m.flagged < 0.0) {
      if (m.start + 2.0 <= options.duration) ++res.moves_unflagged;
    } else {
      res.max_flag_latency = std::max(res.max_flag_latency, m.flagged - m.start);
    }
    if (m.stop < 0.0) continue;  // still moving at the end
    if (m.placed < 0.0) {
      if (m.stop + 5.0 <= options.duration) ++res.moves_unplaced;  // else the run ended first
    } else {
      res.max_place_latency = std::max(res.max_place_latency, m.placed - m.stop);
    }
  }
  return res;
}

}  // namespace rtls::sim
