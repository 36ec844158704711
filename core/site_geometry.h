// Geometry queries on a Site: point in polygon, zones, nearest shelf, nearest aisle lane, and line
// of sight through the shelves. Site frame, metres. Pure functions of their arguments; the pointers
// returned point into the Site passed in and live as long as it does.
#pragma once

#include <cstdint>
#include <limits>
#include <optional>
#include <vector>

#include "core/site.h"
#include "core/types.h"

namespace rtls::core {

inline constexpr double kInfiniteDistance = std::numeric_limits<double>::infinity();

// --- Polygons (any orientation, concave allowed, not self-intersecting) ---

// Even-odd rule. A point exactly on an edge may go either way.
bool PointInPolygon(const std::vector<Vec2>& polygon, const Vec2& p);
// Distance from p to the polygon's boundary, positive inside and negative outside.
double SignedDistanceToPolygon(const std::vector<Vec2>& polygon, const Vec2& p);
// Shoelace area: positive counter-clockwise, negative clockwise.
double PolygonSignedArea(const std::vector<Vec2>& polygon);
// Area centroid (the vertex mean for a degenerate polygon).
Vec2 PolygonCentroid(const std::vector<Vec2>& polygon);
// Closest point of the segment a-b to p, and its parameter in [0, 1].
Vec2 ClosestPointOnSegment(const Vec2& a, const Vec2& b, const Vec2& p, double* t = nullptr);
// True when the 2D segments a-b and c-d touch or cross.
bool SegmentsIntersect(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d);

// --- Zones ---

// The first zone (in file order) whose polygon contains p, or nullptr.
const Zone* ZoneAt(const Site& site, const Vec2& p);
// Signed distance of p to the zone's boundary, positive inside: a tracker enters a zone when this
// is above +margin and leaves it when below -margin (hysteresis).
double ZoneSignedDistance(const Zone& zone, const Vec2& p);

// --- Shelves ---

struct ShelfProximity {
  const Shelf* shelf = nullptr;         // nullptr when the site has no shelves
  int index = -1;                       // into site.shelves
  double distance = kInfiniteDistance;  // m from p to the footprint (0 inside it)
  Vec2 closest = Vec2::Zero();  // closest point of the footprint's boundary (p itself inside)
  // The aisle nearest the shelf's closest point and which side of that aisle's direction the shelf
  // lies on: +1 left (counter-clockwise of the segment direction), -1 right, 0 no aisle.
  const Aisle* aisle = nullptr;
  int side = 0;
};
ShelfProximity NearestShelf(const Site& site, const Vec2& p);

// --- Aisle lanes ---

// Where p projects onto one aisle's centre line.
struct LaneMatch {
  const Aisle* aisle = nullptr;    // nullptr: no aisle (the other fields are meaningless)
  int index = -1;                  // into site.aisles
  int segment = -1;                // segment i runs from polyline[i] to polyline[i + 1]
  Vec2 projected = Vec2::Zero();   // closest point of the centre line
  double along = 0.0;              // m along the polyline from polyline[0] to `projected`
  double lateral = 0.0;            // m, signed: positive left of `direction`
  Vec2 direction = Vec2::UnitX();  // unit direction of the segment
  bool within_width = false;       // |lateral| <= width / 2
  double to_segment_start = 0.0;   // m along the segment back to its start vertex
  double to_segment_end = 0.0;     // m along the segment to its end vertex
  // m along the centre line to the nearest vertex where the lane turns or ends (an interior vertex
  // with a turn of more than ~10 degrees, or either end of the polyline): near one of these a
  // lane constraint should relax.
  double to_turn = 0.0;
  // |angle| between the heading and the lane's axis in [0, pi/2] (lanes are two-way), or 0 when no
  // heading was given.
  double heading_error = 0.0;
};

struct LaneQuery {
  std::optional<double> heading;  // rad, atan2 convention (x axis 0, counter-clockwise positive)
  // Lanes whose axis is more than this off the heading are ignored when a heading is given.
  double max_heading_error = 0.6;  // rad
  // Only lanes with |lateral| <= width / 2 + max_outside qualify (0: strictly within the width).
  double max_outside = 0.0;  // m
};

// Projects p onto one aisle.
LaneMatch ProjectOntoAisle(const Aisle& aisle, const Vec2& p);
// The lane p is on: among the aisles whose width (plus query.max_outside) contains p and whose
// axis agrees with the heading (when given), the one with the smallest |lateral|. Never a lane p is
// not within: returns a match with aisle == nullptr when none qualifies. At a crossing of two
// aisles without a heading, the nearer centre line wins.
LaneMatch NearestLane(const Site& site, const Vec2& p, const LaneQuery& query = {});

// --- Line of sight ---

// True when the 3D segment a-b passes through the shelf's prism (footprint x [0, height]). A
// segment that only touches the boundary may go either way.
bool SegmentHitsShelf(const Shelf& shelf, const Vec3& a, const Vec3& b);

// One shelf prism a segment passes through (LosIndex::Crossings).
struct ShelfCrossing {
  int shelf = -1;       // into site.shelves
  double length = 0.0;  // m of the segment inside the prism
  // m of the segment inside the prism and more than `top_layer` below its top: the part through the
  // goods rather than through the light top (beams, the air over the top pallets). 0 when the
  // segment only clips the top layer.
  double deep_length = 0.0;
  double depth = 0.0;  // m below the prism's top of the segment's lowest point inside it
};

// Precomputed line-of-sight index over a site's shelves: bounding boxes and a uniform grid, so that
// one query costs a few box tests. Build once per site (the simulator calls Blocked per range).
// Immutable after construction, so it is safe to share between threads.
class LosIndex {
 public:
  LosIndex() = default;
  explicit LosIndex(const Site& site, double cell_size = 4.0);

  // True when a-b passes through any shelf prism; *shelf (optional) gets the first one found's
  // index.
  bool Blocked(const Vec3& a, const Vec3& b, int* shelf = nullptr) const;
  // How many shelf prisms a-b passes through (each counted once).
  int CountBlocking(const Vec3& a, const Vec3& b) const;
  // The shelf prisms a-b passes through, each once, in no particular order, into *out (cleared
  // first; reuse it to avoid allocation). `top_layer` (m, >= 0) is how deep below a prism's top
  // the light top reaches (see ShelfCrossing::deep_length). Returns out->size().
  int Crossings(const Vec3& a, const Vec3& b, double top_layer,
                std::vector<ShelfCrossing>* out) const;
  bool empty() const { return shelves_.empty(); }

 private:
  struct Entry {
    std::vector<Vec2> polygon;
    Vec2 min = Vec2::Zero();
    Vec2 max = Vec2::Zero();
    double height = 0.0;
    int site_index = 0;  // into site.shelves (shelves without area or height are left out)
  };
  template <typename Visit>
  void ForCandidates(const Vec3& a, const Vec3& b, Visit visit) const;
  bool Hits(const Entry& e, const Vec3& a, const Vec3& b) const;

  std::vector<Entry> shelves_;
  Vec2 origin_ = Vec2::Zero();
  double cell_ = 4.0;
  int nx_ = 0;
  int ny_ = 0;
  double max_height_ = 0.0;
  std::vector<std::vector<int>> cells_;  // shelf indices per grid cell, row-major (y * nx_ + x)
};

// Convenience over LosIndex for one query (builds nothing: tests every shelf's box, then prism).
bool LineOfSight(const Site& site, const Vec3& a, const Vec3& b);

}  // namespace rtls::core
