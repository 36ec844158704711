#include "tools/plan/planner.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <utility>

#include "core/bounds.h"
#include "core/site_geometry.h"

namespace rtls::plan {
namespace {

using core::Vec2;
using core::Vec3;

bool InRack(const core::Site& site, const Vec2& p) {
  for (const core::Shelf& shelf : site.shelves) {
    if (shelf.height > 0.0 && core::PointInPolygon(shelf.polygon, p)) return true;
  }
  return false;
}

bool Tdoa(const core::Site& site) { return site.radio.mode == core::RadioMode::kTdoa; }

core::BoundOptions Bound(const core::Site& site) {
  core::BoundOptions b;
  b.model = Tdoa(site) ? core::BoundModel::kTdoa : core::BoundModel::kToa;
  b.sigma = Tdoa(site) ? site.radio.tdoa_sigma / std::sqrt(2.0) : site.radio.range_sigma;
  return b;
}

// Points every `spacing` along a - b (both ends included).
void AlongSegment(const Vec2& a, const Vec2& b, double spacing, std::vector<Vec2>* out) {
  const double len = (b - a).norm();
  const int n = std::max(1, static_cast<int>(std::ceil(len / spacing)));
  for (int k = 0; k <= n; ++k) out->push_back(a + (b - a) * (static_cast<double>(k) / n));
}

// One cell of the objective: its point, its zone, the usable existing anchors (sorted by
// distance), its current cost.
struct Cell {
  Vec3 p = Vec3::Zero();
  std::vector<std::pair<double, Vec3>> usable;  // (distance, anchor), nearest first
  double cost = 0.0;
};

class Objective {
 public:
  Objective(const core::Site& site, const PlanOptions& options)
      : site_(site), options_(options), bound_(Bound(site)), los_(site) {
    for (const core::Zone& zone : site.zones) {
      Vec2 lo = zone.polygon.front(), hi = zone.polygon.front();
      for (const Vec2& v : zone.polygon) {
        lo = lo.cwiseMin(v);
        hi = hi.cwiseMax(v);
      }
      for (double y = lo.y() + 0.5 * options.step; y < hi.y(); y += options.step) {
        for (double x = lo.x() + 0.5 * options.step; x < hi.x(); x += options.step) {
          const Vec2 c(x, y);
          if (!core::PointInPolygon(zone.polygon, c) || InRack(site, c)) continue;
          Cell cell;
          cell.p = Vec3(x, y, site.tag_height);
          for (const core::Anchor& a : site.anchors) Offer(&cell, a.pos);
          cell.cost = Cost(cell, nullptr);
          cells_.push_back(std::move(cell));
        }
      }
    }
  }

  double Total() const {
    double sum = 0.0;
    for (const Cell& c : cells_) sum += c.cost;
    return sum;
  }

  // Line of sight and range from `a` to every cell, once per candidate.
  std::vector<int> Visible(const Vec3& a) const {
    std::vector<int> out;
    for (std::size_t i = 0; i < cells_.size(); ++i) {
      if (Usable(a, cells_[i].p)) out.push_back(static_cast<int>(i));
    }
    return out;
  }

  // The change of the total if an anchor at `a` (seeing `visible`) were added.
  double Gain(const Vec3& a, const std::vector<int>& visible) const {
    double delta = 0.0;
    for (int i : visible) {
      const Cell& c = cells_[static_cast<std::size_t>(i)];
      delta += Cost(c, &a) - c.cost;
    }
    return delta;
  }

  void Add(const Vec3& a, const std::vector<int>& visible) {
    for (int i : visible) {
      Cell& c = cells_[static_cast<std::size_t>(i)];
      Insert(&c, a);
      c.cost = Cost(c, nullptr);
    }
  }

  std::size_t cells() const { return cells_.size(); }

 private:
  bool Usable(const Vec3& a, const Vec3& p) const {
    if ((a - p).norm() > options_.prediction.max_range) return false;
    return !(options_.prediction.line_of_sight && los_.Blocked(a, p));
  }

  void Offer(Cell* cell, const Vec3& a) const {
    if (Usable(a, cell->p)) Insert(cell, a);
  }

  static void Insert(Cell* cell, const Vec3& a) {
    const double d = (a - cell->p).norm();
    auto it =
        std::lower_bound(cell->usable.begin(), cell->usable.end(), d,
                         [](const std::pair<double, Vec3>& e, double v) { return e.first < v; });
    cell->usable.insert(it, {d, a});
  }

  // CEP95 of the cell with its usable anchors (and `extra`, when given), the max_links nearest
  // for TOA; uncovered_penalty without a bound.
  double Cost(const Cell& cell, const Vec3* extra) const {
    Vec3 chosen[core::kMaxAnchorsPerEpoch];
    const std::size_t keep = !Tdoa(site_) && options_.prediction.max_links > 0
                                 ? static_cast<std::size_t>(options_.prediction.max_links)
                                 : static_cast<std::size_t>(core::kMaxAnchorsPerEpoch);
    const std::size_t cap = std::min(keep, static_cast<std::size_t>(core::kMaxAnchorsPerEpoch));
    const auto& usable = cell.usable;
    const double extra_d = extra != nullptr ? (*extra - cell.p).norm() : 0.0;
    bool extra_used = extra == nullptr;
    std::size_t n = 0, k = 0;
    while (n < cap && (k < usable.size() || !extra_used)) {
      if (!extra_used && (k >= usable.size() || extra_d < usable[k].first)) {
        chosen[n++] = *extra;
        extra_used = true;
      } else {
        chosen[n++] = usable[k++].second;
      }
    }
    const core::PointBound b = core::CramerRaoBound(chosen, static_cast<int>(n), cell.p, bound_);
    return b.ok ? b.cep95 : options_.uncovered_penalty;
  }

 private:
  const core::Site& site_;
  const PlanOptions& options_;
  core::BoundOptions bound_;
  core::LosIndex los_;
  std::vector<Cell> cells_;
};

}  // namespace

std::vector<Candidate> CandidateMounts(const core::Site& site, const PlanOptions& options) {
  double h = options.mount_height;
  if (!(h > 0.0)) {
    std::vector<double> z;
    for (const core::Anchor& a : site.anchors) z.push_back(a.pos.z());
    std::sort(z.begin(), z.end());
    h = z.empty() ? 3.0 : z[z.size() / 2];
  }
  std::vector<Candidate> out;
  const auto keep = [&](const Vec2& p, std::string where) {
    if (p.x() < site.bounds_min.x() || p.y() < site.bounds_min.y() || p.x() > site.bounds_max.x() ||
        p.y() > site.bounds_max.y()) {
      return;
    }
    const Vec3 q(p.x(), p.y(), h);
    for (const core::Anchor& a : site.anchors) {
      if ((a.pos - q).norm() < options.min_separation) return;
    }
    for (const Candidate& c : out) {
      if ((c.pos - q).norm() < 1e-6) return;
    }
    out.push_back({q, std::move(where)});
  };
  // Walls: the bounds' rectangle, inset.
  const Vec2 lo = site.bounds_min + Vec2::Constant(options.wall_inset);
  const Vec2 hi = site.bounds_max - Vec2::Constant(options.wall_inset);
  const Vec2 corners[4] = {lo, Vec2(hi.x(), lo.y()), hi, Vec2(lo.x(), hi.y())};
  for (int e = 0; e < 4; ++e) {
    std::vector<Vec2> pts;
    AlongSegment(corners[e], corners[(e + 1) % 4], options.wall_spacing, &pts);
    for (const Vec2& p : pts) keep(p, "wall");
  }
  // Rack uprights: along every side of each rack footprint, just outside it.
  for (const core::Shelf& shelf : site.shelves) {
    const std::size_t n = shelf.polygon.size();
    if (n < 3) continue;
    const Vec2 centre = core::PolygonCentroid(shelf.polygon);
    for (std::size_t i = 0; i < n; ++i) {
      const Vec2 a = shelf.polygon[i], b = shelf.polygon[(i + 1) % n];
      std::vector<Vec2> pts;
      AlongSegment(a, b, options.rack_spacing, &pts);
      for (const Vec2& p : pts) {
        const Vec2 out_dir = (p - centre).normalized();
        keep(p + 0.1 * out_dir, "rack " + shelf.id);
      }
    }
  }
  return out;
}

std::vector<ZoneAccuracy> PredictZones(const core::Site& site,
                                       const core::PredictionOptions& prediction) {
  // As core/engine.cc's zone prediction: 1 m grid at the tag height, racks left out.
  std::vector<Vec3> anchor_pos;
  for (const core::Anchor& a : site.anchors) anchor_pos.push_back(a.pos);
  const core::LosIndex los(site);
  std::vector<ZoneAccuracy> out;
  for (const core::Zone& zone : site.zones) {
    core::GridOptions grid;
    grid.step = 1.0;
    grid.height = site.tag_height;
    const bool tdoa = Tdoa(site);
    grid.model = tdoa ? core::BoundModel::kTdoa : core::BoundModel::kToa;
    grid.sigma = tdoa ? site.radio.tdoa_sigma / std::sqrt(2.0) : site.radio.range_sigma;
    grid.max_range = prediction.max_range;
    grid.usable_anchors = [&](const Vec2& cell, std::vector<Vec3>* usable) {
      if (InRack(site, cell)) return false;
      const Vec3 p(cell.x(), cell.y(), site.tag_height);
      for (const Vec3& a : anchor_pos) {
        if ((a - p).norm() > prediction.max_range) continue;
        if (prediction.line_of_sight && los.Blocked(a, p)) continue;
        usable->push_back(a);
      }
      const std::size_t keep = static_cast<std::size_t>(std::max(0, prediction.max_links));
      if (!tdoa && keep > 0 && usable->size() > keep) {
        std::partial_sort(usable->begin(), usable->begin() + static_cast<std::ptrdiff_t>(keep),
                          usable->end(), [&](const Vec3& a, const Vec3& b) {
                            return (a - p).squaredNorm() < (b - p).squaredNorm();
                          });
        usable->resize(keep);
      }
      return true;
    };
    const core::AccuracyGrid g = core::PredictAccuracyGrid(anchor_pos, zone.polygon, grid);
    ZoneAccuracy z;
    z.id = zone.id;
    z.cep95 = g.mean_cep95;
    z.rmse = g.mean_rmse;
    z.coverage = g.cells > 0 ? static_cast<double>(g.covered) / g.cells : 0.0;
    out.push_back(z);
  }
  return out;
}

core::Status PlanAnchors(const core::Site& site, const PlanOptions& options, PlanResult* out) {
  if (options.add < 0) return core::Status::Error("--add: expected a count >= 0");
  if (!(options.step > 0.0)) return core::Status::Error("step: expected > 0 m");
  if (!(options.wall_spacing > 0.0) || !(options.rack_spacing > 0.0)) {
    return core::Status::Error("spacing: expected > 0 m");
  }
  if (site.zones.empty()) return core::Status::Error("site: no zones to plan for");
  *out = PlanResult();
  out->site = site;
  out->before = PredictZones(site, options.prediction);
  out->candidates = CandidateMounts(site, options);
  Objective objective(site, options);
  out->objective_before = objective.Total();
  (void)objective.cells();
  // Per candidate, the cells it sees (computed once), and whether it is still free.
  std::vector<std::vector<int>> visible;
  visible.reserve(out->candidates.size());
  for (const Candidate& c : out->candidates) visible.push_back(objective.Visible(c.pos));
  std::vector<bool> taken(out->candidates.size(), false);
  const auto meets_target = [&](const std::vector<ZoneAccuracy>& zones) {
    if (!(options.target_cep95 > 0.0)) return false;
    for (const ZoneAccuracy& z : zones) {
      if (z.cep95 > options.target_cep95) return false;
    }
    return true;
  };
  std::vector<ZoneAccuracy> now = out->before;
  for (int k = 0; k < options.add && !meets_target(now); ++k) {
    int best = -1;
    double best_gain = 0.0;
    for (std::size_t i = 0; i < out->candidates.size(); ++i) {
      if (taken[i]) continue;
      const Vec3& a = out->candidates[i].pos;
      bool near = false;
      for (const core::Anchor& added : out->added)
        near = near || (added.pos - a).norm() < options.min_separation;
      if (near) continue;
      const double gain = objective.Gain(a, visible[i]);
      if (gain < best_gain - 1e-12) {
        best_gain = gain;
        best = static_cast<int>(i);
      }
    }
    if (best < 0) break;  // nothing lowers the objective any more
    const auto b = static_cast<std::size_t>(best);
    taken[b] = true;
    objective.Add(out->candidates[b].pos, visible[b]);
    core::Anchor anchor;
    char id[32];
    std::snprintf(id, sizeof id, "%s%02d", options.id_prefix.c_str(), k + 1);
    anchor.id = id;
    anchor.pos = out->candidates[b].pos;
    out->added.push_back(anchor);
    out->added_where.push_back(out->candidates[b].where);
    out->site.anchors.push_back(anchor);
    if (options.target_cep95 > 0.0) now = PredictZones(out->site, options.prediction);
  }
  out->objective_after = objective.Total();
  out->after = PredictZones(out->site, options.prediction);
  return core::Status::Ok();
}

}  // namespace rtls::plan
