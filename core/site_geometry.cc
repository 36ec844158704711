#include "core/site_geometry.h"

#include <algorithm>
#include <cmath>
#include <utility>

namespace rtls::core {
namespace {

constexpr double kPi = 3.14159265358979323846;
// An interior vertex whose direction changes by more than this is a turn of the lane.
constexpr double kTurnAngle = 10.0 * kPi / 180.0;

double Cross2(const Vec2& u, const Vec2& v) { return u.x() * v.y() - u.y() * v.x(); }

double Orient(const Vec2& o, const Vec2& a, const Vec2& b) { return Cross2(a - o, b - o); }

bool OnSegment(const Vec2& a, const Vec2& b, const Vec2& p) {
  return std::min(a.x(), b.x()) <= p.x() && p.x() <= std::max(a.x(), b.x()) &&
         std::min(a.y(), b.y()) <= p.y() && p.y() <= std::max(a.y(), b.y());
}

// The angle between a heading and a two-way lane axis, folded into [0, pi/2].
double AxisError(double heading, const Vec2& dir) {
  double d = std::atan2(dir.y(), dir.x()) - heading;
  d = std::fmod(d, kPi);  // lanes are two-way: the axis is defined modulo pi
  if (d < 0) d += kPi;
  return std::min(d, kPi - d);
}

// Projection of p onto `aisle`, the best segment by distance among those passing the heading filter
// (heading == nullptr: all). Returns false when no segment passes.
bool Project(const Aisle& aisle, const Vec2& p, const double* heading, double max_heading_error,
             LaneMatch* out) {
  const std::vector<Vec2>& line = aisle.polyline;
  if (line.size() < 2) return false;
  double best = kInfiniteDistance;
  double along_start = 0.0;  // cumulative length at the current segment's start
  double best_along = 0.0;
  for (size_t i = 0; i + 1 < line.size(); ++i) {
    const Vec2& a = line[i];
    const Vec2& b = line[i + 1];
    const double len = (b - a).norm();
    if (len <= 0.0) continue;
    const Vec2 dir = (b - a) / len;
    double herr = 0.0;
    if (heading != nullptr) {
      herr = AxisError(*heading, dir);
      if (herr > max_heading_error) {
        along_start += len;
        continue;
      }
    }
    double t = 0.0;
    const Vec2 q = ClosestPointOnSegment(a, b, p, &t);
    const double dist = (p - q).norm();
    if (dist < best) {
      best = dist;
      out->segment = static_cast<int>(i);
      out->projected = q;
      out->direction = dir;
      const double side = Cross2(dir, p - a);
      out->lateral = side < 0.0 ? -dist : dist;
      out->to_segment_start = t * len;
      out->to_segment_end = (1.0 - t) * len;
      out->heading_error = herr;
      best_along = along_start + t * len;
    }
    along_start += len;
  }
  if (!(best < kInfiniteDistance)) return false;
  out->aisle = &aisle;
  out->along = best_along;
  out->within_width = std::abs(out->lateral) <= 0.5 * aisle.width;
  // Distance along the centre line to the nearest end or turn vertex.
  double cum = 0.0;
  double to_turn = best_along;  // vertex 0 is an end
  for (size_t k = 1; k < line.size(); ++k) {
    cum += (line[k] - line[k - 1]).norm();
    bool turn = k + 1 == line.size();
    if (!turn) {
      const Vec2 u = (line[k] - line[k - 1]).normalized();
      const Vec2 v = (line[k + 1] - line[k]).normalized();
      turn = std::acos(std::clamp(u.dot(v), -1.0, 1.0)) > kTurnAngle;
    }
    if (turn) to_turn = std::min(to_turn, std::abs(cum - best_along));
  }
  out->to_turn = to_turn;
  return true;
}

// Does the 2D segment p-q meet the polygon (cross an edge or lie inside)?
bool SegmentMeetsPolygon(const std::vector<Vec2>& poly, const Vec2& p, const Vec2& q) {
  if (PointInPolygon(poly, p)) return true;
  const size_t n = poly.size();
  for (size_t i = 0; i < n; ++i) {
    if (SegmentsIntersect(p, q, poly[i], poly[(i + 1) % n])) return true;
  }
  return false;
}

// The grid column (or row) of coordinate v, clamped to [0, n - 1], for any v (NaN and values far
// off the grid included: a plain cast to int of those would be undefined).
int CellIndex(double v, double origin, double cell, int n) {
  const double c = (v - origin) / cell;
  if (!(c >= 1.0)) return 0;
  if (c >= static_cast<double>(n - 1)) return n - 1;
  return static_cast<int>(c);
}

// The parameter range [t0, t1] of a-b with z in [0, height]; false when empty.
bool ClipZ(const Vec3& a, const Vec3& b, double height, double* t0, double* t1) {
  const double dz = b.z() - a.z();
  if (std::abs(dz) < 1e-12) {
    if (a.z() < 0.0 || a.z() > height) return false;
    *t0 = 0.0;
    *t1 = 1.0;
    return true;
  }
  const double ta = (0.0 - a.z()) / dz;
  const double tb = (height - a.z()) / dz;
  *t0 = std::max(0.0, std::min(ta, tb));
  *t1 = std::min(1.0, std::max(ta, tb));
  return *t0 <= *t1;
}

bool BoxesOverlap(const Vec2& amin, const Vec2& amax, const Vec2& bmin, const Vec2& bmax) {
  return amin.x() <= bmax.x() && bmin.x() <= amax.x() && amin.y() <= bmax.y() &&
         bmin.y() <= amax.y();
}

bool HitsPrism(const std::vector<Vec2>& poly, const Vec2& pmin, const Vec2& pmax, double height,
               const Vec3& a, const Vec3& b) {
  double t0 = 0.0;
  double t1 = 0.0;
  if (!ClipZ(a, b, height, &t0, &t1)) return false;
  const Vec2 a2(a.x(), a.y());
  const Vec2 d2(b.x() - a.x(), b.y() - a.y());
  const Vec2 p = a2 + t0 * d2;
  const Vec2 q = a2 + t1 * d2;
  if (!BoxesOverlap(p.cwiseMin(q), p.cwiseMax(q), pmin, pmax)) return false;
  return SegmentMeetsPolygon(poly, p, q);
}

// The parameter intervals of the 2D segment p + s (q - p), s in [0, 1], that lie inside the polygon
// (even-odd), appended to *out as (s0, s1) pairs; returns how many.
int InsideIntervals(const std::vector<Vec2>& poly, const Vec2& p, const Vec2& q,
                    std::vector<std::pair<double, double>>* out);

}  // namespace

bool PointInPolygon(const std::vector<Vec2>& polygon, const Vec2& p) {
  bool inside = false;
  const size_t n = polygon.size();
  for (size_t i = 0, j = n - 1; i < n; j = i++) {
    const Vec2& a = polygon[i];
    const Vec2& b = polygon[j];
    if ((a.y() > p.y()) != (b.y() > p.y())) {
      const double x = a.x() + (p.y() - a.y()) * (b.x() - a.x()) / (b.y() - a.y());
      if (p.x() < x) inside = !inside;
    }
  }
  return inside;
}

double SignedDistanceToPolygon(const std::vector<Vec2>& polygon, const Vec2& p) {
  if (polygon.empty()) return -kInfiniteDistance;
  double best = kInfiniteDistance;
  const size_t n = polygon.size();
  for (size_t i = 0; i < n; ++i) {
    const Vec2 q = ClosestPointOnSegment(polygon[i], polygon[(i + 1) % n], p);
    best = std::min(best, (p - q).norm());
  }
  return PointInPolygon(polygon, p) ? best : -best;
}

double PolygonSignedArea(const std::vector<Vec2>& polygon) {
  double a = 0.0;
  const size_t n = polygon.size();
  for (size_t i = 0; i < n; ++i) a += Cross2(polygon[i], polygon[(i + 1) % n]);
  return 0.5 * a;
}

Vec2 PolygonCentroid(const std::vector<Vec2>& polygon) {
  const size_t n = polygon.size();
  if (n == 0) return Vec2::Zero();
  Vec2 mean = Vec2::Zero();
  for (const Vec2& v : polygon) mean += v;
  mean /= static_cast<double>(n);
  // Relative to the mean, for precision with large coordinates.
  double a = 0.0;
  Vec2 c = Vec2::Zero();
  for (size_t i = 0; i < n; ++i) {
    const Vec2 u = polygon[i] - mean;
    const Vec2 v = polygon[(i + 1) % n] - mean;
    const double w = Cross2(u, v);
    a += w;
    c += w * (u + v);
  }
  if (std::abs(a) < 1e-12) return mean;
  return mean + c / (3.0 * a);
}

Vec2 ClosestPointOnSegment(const Vec2& a, const Vec2& b, const Vec2& p, double* t) {
  const Vec2 d = b - a;
  const double len2 = d.squaredNorm();
  double s = len2 > 0.0 ? (p - a).dot(d) / len2 : 0.0;
  s = std::clamp(s, 0.0, 1.0);
  if (t != nullptr) *t = s;
  return a + s * d;
}

bool SegmentsIntersect(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d) {
  const double d1 = Orient(c, d, a);
  const double d2 = Orient(c, d, b);
  const double d3 = Orient(a, b, c);
  const double d4 = Orient(a, b, d);
  if (((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) && ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0))) {
    return true;
  }
  return (d1 == 0 && OnSegment(c, d, a)) || (d2 == 0 && OnSegment(c, d, b)) ||
         (d3 == 0 && OnSegment(a, b, c)) || (d4 == 0 && OnSegment(a, b, d));
}

const Zone* ZoneAt(const Site& site, const Vec2& p) {
  for (const Zone& z : site.zones) {
    if (PointInPolygon(z.polygon, p)) return &z;
  }
  return nullptr;
}

double ZoneSignedDistance(const Zone& zone, const Vec2& p) {
  return SignedDistanceToPolygon(zone.polygon, p);
}

ShelfProximity NearestShelf(const Site& site, const Vec2& p) {
  ShelfProximity out;
  for (size_t i = 0; i < site.shelves.size(); ++i) {
    const Shelf& s = site.shelves[i];
    if (s.polygon.size() < 3) continue;
    double dist = kInfiniteDistance;
    Vec2 closest = p;
    if (PointInPolygon(s.polygon, p)) {
      dist = 0.0;
    } else {
      const size_t n = s.polygon.size();
      for (size_t k = 0; k < n; ++k) {
        const Vec2 q = ClosestPointOnSegment(s.polygon[k], s.polygon[(k + 1) % n], p);
        const double d = (p - q).norm();
        if (d < dist) {
          dist = d;
          closest = q;
        }
      }
    }
    if (dist < out.distance) {
      out.shelf = &s;
      out.index = static_cast<int>(i);
      out.distance = dist;
      out.closest = closest;
    }
  }
  if (out.shelf == nullptr) return out;
  // The aisle nearest p, and the side of it the shelf is on: judged by the shelf's closest point
  // (its face towards p), or by its centroid when p is inside the shelf.
  LaneMatch best;
  double best_dist = kInfiniteDistance;
  for (const Aisle& a : site.aisles) {
    LaneMatch m;
    if (!Project(a, p, nullptr, 0.0, &m)) continue;
    if (std::abs(m.lateral) < best_dist) {
      best_dist = std::abs(m.lateral);
      best = m;
    }
  }
  if (best.aisle != nullptr) {
    out.aisle = best.aisle;
    const Vec2 probe = out.distance > 0.0 ? out.closest : PolygonCentroid(out.shelf->polygon);
    const Vec2& a = best.aisle->polyline[static_cast<size_t>(best.segment)];
    const double side = Cross2(best.direction, probe - a);
    out.side = side > 0.0 ? 1 : (side < 0.0 ? -1 : 0);
  }
  return out;
}

LaneMatch ProjectOntoAisle(const Aisle& aisle, const Vec2& p) {
  LaneMatch m;
  Project(aisle, p, nullptr, 0.0, &m);
  return m;
}

LaneMatch NearestLane(const Site& site, const Vec2& p, const LaneQuery& query) {
  LaneMatch best;
  double best_abs = kInfiniteDistance;
  const double* heading = query.heading ? &*query.heading : nullptr;
  for (size_t i = 0; i < site.aisles.size(); ++i) {
    const Aisle& a = site.aisles[i];
    LaneMatch m;
    if (!Project(a, p, heading, query.max_heading_error, &m)) continue;
    const double lat = std::abs(m.lateral);
    if (lat > 0.5 * a.width + std::max(0.0, query.max_outside)) continue;
    if (lat < best_abs) {
      best_abs = lat;
      best = m;
      best.index = static_cast<int>(i);
    }
  }
  return best;
}

bool SegmentHitsShelf(const Shelf& shelf, const Vec3& a, const Vec3& b) {
  if (shelf.polygon.size() < 3) return false;
  Vec2 mn = shelf.polygon[0];
  Vec2 mx = shelf.polygon[0];
  for (const Vec2& v : shelf.polygon) {
    mn = mn.cwiseMin(v);
    mx = mx.cwiseMax(v);
  }
  return HitsPrism(shelf.polygon, mn, mx, shelf.height, a, b);
}

bool LineOfSight(const Site& site, const Vec3& a, const Vec3& b) {
  for (const Shelf& s : site.shelves) {
    if (SegmentHitsShelf(s, a, b)) return false;
  }
  return true;
}

LosIndex::LosIndex(const Site& site, double cell_size) : cell_(cell_size > 0.1 ? cell_size : 4.0) {
  Vec2 gmin = Vec2::Constant(kInfiniteDistance);
  Vec2 gmax = Vec2::Constant(-kInfiniteDistance);
  for (size_t si = 0; si < site.shelves.size(); ++si) {
    const Shelf& s = site.shelves[si];
    if (s.polygon.size() < 3 || !(s.height > 0.0)) continue;
    Entry e;
    e.site_index = static_cast<int>(si);
    e.polygon = s.polygon;
    e.min = e.max = s.polygon[0];
    for (const Vec2& v : s.polygon) {
      e.min = e.min.cwiseMin(v);
      e.max = e.max.cwiseMax(v);
    }
    e.height = s.height;
    gmin = gmin.cwiseMin(e.min);
    gmax = gmax.cwiseMax(e.max);
    max_height_ = std::max(max_height_, e.height);
    shelves_.push_back(std::move(e));
  }
  if (shelves_.empty()) return;
  origin_ = gmin;
  // The site file only asks for finite coordinates, so the extent may overflow an int of cells (or
  // even a double: gmax - gmin = inf). Count the cells in double and coarsen them until the grid
  // has at most a million; an infinite extent gets one cell, which ForCandidates scans whole.
  const double wx = gmax.x() - gmin.x();
  const double wy = gmax.y() - gmin.y();
  if (!std::isfinite(wx) || !std::isfinite(wy)) {
    nx_ = ny_ = 1;
    cells_.assign(1, {});
    for (size_t k = 0; k < shelves_.size(); ++k) cells_[0].push_back(static_cast<int>(k));
    return;
  }
  const auto cells_along = [this](double w) { return std::max(1.0, std::ceil(w / cell_)); };
  while (cells_along(wx) * cells_along(wy) > 1e6) cell_ *= 2.0;
  nx_ = static_cast<int>(cells_along(wx));
  ny_ = static_cast<int>(cells_along(wy));
  cells_.assign(static_cast<size_t>(nx_) * static_cast<size_t>(ny_), {});
  for (size_t k = 0; k < shelves_.size(); ++k) {
    const Entry& e = shelves_[k];
    const int i0 = CellIndex(e.min.x(), origin_.x(), cell_, nx_);
    const int i1 = CellIndex(e.max.x(), origin_.x(), cell_, nx_);
    const int j0 = CellIndex(e.min.y(), origin_.y(), cell_, ny_);
    const int j1 = CellIndex(e.max.y(), origin_.y(), cell_, ny_);
    for (int j = j0; j <= j1; ++j) {
      for (int i = i0; i <= i1; ++i) {
        cells_[static_cast<size_t>(j) * static_cast<size_t>(nx_) + static_cast<size_t>(i)]
            .push_back(static_cast<int>(k));
      }
    }
  }
}

bool LosIndex::Hits(const Entry& e, const Vec3& a, const Vec3& b) const {
  return HitsPrism(e.polygon, e.min, e.max, e.height, a, b);
}

// Calls visit(shelf index) for the shelves in the grid cells the segment's part below the tallest
// shelf passes over (a shelf may come more than once); stops when visit returns true.
template <typename Visit>
void LosIndex::ForCandidates(const Vec3& a, const Vec3& b, Visit visit) const {
  if (shelves_.empty()) return;
  double t0 = 0.0;
  double t1 = 0.0;
  if (!ClipZ(a, b, max_height_, &t0, &t1)) return;
  if (nx_ == 1 && ny_ == 1) {  // one cell (also the fallback for an infinite extent): every shelf
    for (int k : cells_[0]) {
      if (visit(k)) return;
    }
    return;
  }
  const Vec2 a2(a.x(), a.y());
  const Vec2 d2(b.x() - a.x(), b.y() - a.y());
  Vec2 p = a2 + t0 * d2;
  Vec2 q = a2 + t1 * d2;
  if (p.x() > q.x()) std::swap(p, q);
  const double gx1 = origin_.x() + nx_ * cell_;
  const double gy1 = origin_.y() + ny_ * cell_;
  const double xlo = std::max(p.x(), origin_.x());
  const double xhi = std::min(q.x(), gx1);
  if (xlo > xhi) return;
  if (std::max(p.y(), q.y()) < origin_.y() || std::min(p.y(), q.y()) > gy1) return;
  const double dx = q.x() - p.x();
  const double slope = dx > 1e-12 ? (q.y() - p.y()) / dx : 0.0;
  const int i0 = CellIndex(xlo, origin_.x(), cell_, nx_);
  const int i1 = CellIndex(xhi, origin_.x(), cell_, nx_);
  for (int i = i0; i <= i1; ++i) {
    // The segment's y-range over this column.
    double ylo;
    double yhi;
    if (dx > 1e-12) {
      const double cx0 = std::max(xlo, origin_.x() + i * cell_);
      const double cx1 = std::min(xhi, origin_.x() + (i + 1) * cell_);
      const double ya = p.y() + slope * (cx0 - p.x());
      const double yb = p.y() + slope * (cx1 - p.x());
      ylo = std::min(ya, yb);
      yhi = std::max(ya, yb);
    } else {
      ylo = std::min(p.y(), q.y());
      yhi = std::max(p.y(), q.y());
    }
    if (yhi < origin_.y() || ylo > gy1) continue;
    const int j0 = CellIndex(ylo, origin_.y(), cell_, ny_);
    const int j1 = CellIndex(yhi, origin_.y(), cell_, ny_);
    for (int j = j0; j <= j1; ++j) {
      for (int k :
           cells_[static_cast<size_t>(j) * static_cast<size_t>(nx_) + static_cast<size_t>(i)]) {
        if (visit(k)) return;
      }
    }
  }
}

bool LosIndex::Blocked(const Vec3& a, const Vec3& b, int* shelf) const {
  bool blocked = false;
  ForCandidates(a, b, [&](int k) {
    if (!Hits(shelves_[static_cast<size_t>(k)], a, b)) return false;
    blocked = true;
    if (shelf != nullptr) *shelf = shelves_[static_cast<size_t>(k)].site_index;
    return true;
  });
  return blocked;
}

int LosIndex::CountBlocking(const Vec3& a, const Vec3& b) const {
  // Few shelves block one link, so a small list of the ones found dedupes cheaply.
  std::vector<int> found;
  ForCandidates(a, b, [&](int k) {
    if (std::find(found.begin(), found.end(), k) != found.end()) return false;
    if (Hits(shelves_[static_cast<size_t>(k)], a, b)) found.push_back(k);
    return false;
  });
  return static_cast<int>(found.size());
}

}  // namespace rtls::core

namespace rtls::core {
namespace {

int InsideIntervals(const std::vector<Vec2>& poly, const Vec2& p, const Vec2& q,
                    std::vector<std::pair<double, double>>* out) {
  // The segment's crossings with every edge split it into pieces that are wholly inside or
  // outside; each piece is judged by its midpoint.
  std::vector<double> cuts;
  cuts.reserve(poly.size() + 2);
  cuts.push_back(0.0);
  cuts.push_back(1.0);
  const Vec2 d = q - p;
  const size_t n = poly.size();
  for (size_t i = 0; i < n; ++i) {
    const Vec2& c = poly[i];
    const Vec2 e = poly[(i + 1) % n] - c;
    const double den = d.x() * e.y() - d.y() * e.x();
    if (std::abs(den) < 1e-15) continue;
    const Vec2 cp = c - p;
    const double s = (cp.x() * e.y() - cp.y() * e.x()) / den;
    const double u = (cp.x() * d.y() - cp.y() * d.x()) / den;
    if (s > 0.0 && s < 1.0 && u >= 0.0 && u <= 1.0) cuts.push_back(s);
  }
  double* begin = cuts.data();
  double* end = cuts.data() + cuts.size();
  std::sort(begin, end);
  int added = 0;
  for (double* it = begin; it + 1 < end; ++it) {
    const double s0 = *it;
    const double s1 = *(it + 1);
    if (s1 - s0 < 1e-12) continue;
    if (!PointInPolygon(poly, p + (0.5 * (s0 + s1)) * d)) continue;
    if (!out->empty() && added > 0 && std::abs(out->back().second - s0) < 1e-12) {
      out->back().second = s1;  // two pieces split by a vertex on the inside: one interval
    } else {
      out->emplace_back(s0, s1);
      ++added;
    }
  }
  return added;
}

}  // namespace

int LosIndex::Crossings(const Vec3& a, const Vec3& b, double top_layer,
                        std::vector<ShelfCrossing>* out) const {
  out->clear();
  const double total = (b - a).norm();
  std::vector<std::pair<double, double>> pieces;
  ForCandidates(a, b, [&](int k) {
    for (const ShelfCrossing& c : *out) {
      if (c.shelf == shelves_[static_cast<size_t>(k)].site_index) return false;
    }
    const Entry& e = shelves_[static_cast<size_t>(k)];
    if (!Hits(e, a, b)) return false;
    double t0 = 0.0;
    double t1 = 0.0;
    if (!ClipZ(a, b, e.height, &t0, &t1)) return false;
    // Inside intervals of the z-clipped part, in the parameter of a-b.
    const Vec2 a2(a.x(), a.y());
    const Vec2 d2(b.x() - a.x(), b.y() - a.y());
    pieces.clear();
    InsideIntervals(e.polygon, a2 + t0 * d2, a2 + t1 * d2, &pieces);
    double dt0 = 0.0;
    double dt1 = 0.0;
    const bool deep = ClipZ(a, b, e.height - std::max(0.0, top_layer), &dt0, &dt1);
    ShelfCrossing c;
    c.shelf = e.site_index;
    double zmin = kInfiniteDistance;
    for (const auto& [s0, s1] : pieces) {
      const double u0 = t0 + s0 * (t1 - t0);
      const double u1 = t0 + s1 * (t1 - t0);
      c.length += (u1 - u0) * total;
      zmin = std::min({zmin, a.z() + u0 * (b.z() - a.z()), a.z() + u1 * (b.z() - a.z())});
      if (deep) {
        const double v0 = std::max(u0, dt0);
        const double v1 = std::min(u1, dt1);
        if (v1 > v0) c.deep_length += (v1 - v0) * total;
      }
    }
    if (pieces.empty()) {
      // Touching the boundary only (Hits may go either way there): a crossing of no length.
      zmin = std::min(a.z() + t0 * (b.z() - a.z()), a.z() + t1 * (b.z() - a.z()));
    }
    c.depth = std::clamp(e.height - zmin, 0.0, e.height);
    out->push_back(c);
    return false;
  });
  return static_cast<int>(out->size());
}

}  // namespace rtls::core
