// Geometry on a site: polygons, zones, shelves, aisle lanes, line of sight.
#include "core/site_geometry.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

#include "test_util.h"

namespace rtls::core {
namespace {

constexpr double kPi = 3.14159265358979323846;

std::vector<Vec2> Square(double x0, double y0, double x1, double y1, bool clockwise = false) {
  std::vector<Vec2> p = {{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}};
  if (clockwise) std::reverse(p.begin(), p.end());
  return p;
}

// A U opening upwards: 0..6 wide, 0..6 high, with a notch x in [2, 4], y in [2, 6] cut out.
std::vector<Vec2> UShape(bool clockwise = false) {
  std::vector<Vec2> p = {{0, 0}, {6, 0}, {6, 6}, {4, 6}, {4, 2}, {2, 2}, {2, 6}, {0, 6}};
  if (clockwise) std::reverse(p.begin(), p.end());
  return p;
}

TEST(PointInPolygon, WorksForBothOrientations) {
  for (bool cw : {false, true}) {
    const auto sq = Square(0, 0, 10, 10, cw);
    EXPECT_TRUE(PointInPolygon(sq, Vec2(5, 5)));
    EXPECT_TRUE(PointInPolygon(sq, Vec2(0.01, 9.99)));
    EXPECT_FALSE(PointInPolygon(sq, Vec2(-0.01, 5)));
    EXPECT_FALSE(PointInPolygon(sq, Vec2(5, 10.5)));
  }
}

TEST(PointInPolygon, TreatsTheNotchOfAConcavePolygonAsOutside) {
  for (bool cw : {false, true}) {
    const auto u = UShape(cw);
    EXPECT_TRUE(PointInPolygon(u, Vec2(1, 5)));   // left arm
    EXPECT_TRUE(PointInPolygon(u, Vec2(5, 5)));   // right arm
    EXPECT_TRUE(PointInPolygon(u, Vec2(3, 1)));   // base
    EXPECT_FALSE(PointInPolygon(u, Vec2(3, 4)));  // the notch
    EXPECT_FALSE(PointInPolygon(u, Vec2(3, 7)));
  }
}

TEST(SignedDistanceToPolygon, IsPositiveInsideAndNegativeOutside) {
  const auto sq = Square(0, 0, 10, 10, true);
  // (5, 5) is 5 from every side; (12, 5) is 2 right of x = 10; (13, 14) is 5 from the corner (10,
  // 10).
  EXPECT_DOUBLE_EQ(SignedDistanceToPolygon(sq, Vec2(5, 5)), 5.0);
  EXPECT_DOUBLE_EQ(SignedDistanceToPolygon(sq, Vec2(9, 5)), 1.0);
  EXPECT_DOUBLE_EQ(SignedDistanceToPolygon(sq, Vec2(12, 5)), -2.0);
  EXPECT_DOUBLE_EQ(SignedDistanceToPolygon(sq, Vec2(13, 14)), -5.0);
  // In the U's notch at (3, 4): 1 m from each inner wall x = 2 and x = 4, and 2 from the floor y
  // = 2.
  EXPECT_DOUBLE_EQ(SignedDistanceToPolygon(UShape(), Vec2(3, 4)), -1.0);
  // In the left arm at (1, 4): 1 from x = 0 and from x = 2.
  EXPECT_DOUBLE_EQ(SignedDistanceToPolygon(UShape(), Vec2(1, 4)), 1.0);
}

TEST(PolygonSignedArea, IsPositiveCounterClockwiseAndNegativeClockwise) {
  EXPECT_DOUBLE_EQ(PolygonSignedArea(Square(0, 0, 2, 3)), 6.0);
  EXPECT_DOUBLE_EQ(PolygonSignedArea(Square(0, 0, 2, 3, true)), -6.0);
  // The U: 36 minus the 2 x 4 notch = 28.
  EXPECT_DOUBLE_EQ(PolygonSignedArea(UShape()), 28.0);
}

TEST(PolygonCentroid, FindsTheAreaCentreOfAConcaveShape) {
  // The U is symmetric about x = 3. In y: the full square (area 36, centre y 3) minus the notch
  // (area 8, centre y 4): (36 * 3 - 8 * 4) / 28 = 76 / 28.
  const Vec2 c = PolygonCentroid(UShape(true));
  EXPECT_NEAR(c.x(), 3.0, 1e-12);
  EXPECT_NEAR(c.y(), 76.0 / 28.0, 1e-12);
}

TEST(SegmentsIntersect, DetectsCrossingTouchingAndDisjointSegments) {
  EXPECT_TRUE(SegmentsIntersect({0, 0}, {2, 2}, {0, 2}, {2, 0}));
  EXPECT_TRUE(SegmentsIntersect({0, 0}, {2, 0}, {1, 0}, {1, 5}));  // T touch
  EXPECT_TRUE(SegmentsIntersect({0, 0}, {2, 0}, {1, 0}, {3, 0}));  // collinear overlap
  EXPECT_FALSE(SegmentsIntersect({0, 0}, {2, 0}, {3, 0}, {4, 0}));
  EXPECT_FALSE(SegmentsIntersect({0, 0}, {2, 2}, {0, 1}, {1, 2}));  // parallel
}

Site TwoZoneSite() {
  Site site;
  site.bounds_max = Vec2(20, 10);
  site.zones.push_back({"Z1", "west", Square(0, 0, 10, 10), {}});
  site.zones.push_back({"Z2", "east", Square(10, 0, 20, 10, true), {}});
  return site;
}

TEST(ZoneAt, ReturnsTheZoneContainingThePointOrNull) {
  const Site site = TwoZoneSite();
  ASSERT_NE(ZoneAt(site, Vec2(3, 3)), nullptr);
  EXPECT_EQ(ZoneAt(site, Vec2(3, 3))->id, "Z1");
  EXPECT_EQ(ZoneAt(site, Vec2(13, 3))->id, "Z2");
  EXPECT_EQ(ZoneAt(site, Vec2(25, 3)), nullptr);
}

TEST(ZoneSignedDistance, GivesTheMarginForHysteresisAcrossABoundary) {
  const Site site = TwoZoneSite();
  // At x = 10.2 the point is 0.2 inside Z2 and 0.2 outside Z1: with a 0.3 m margin it has neither
  // entered Z2 nor left Z1.
  EXPECT_NEAR(ZoneSignedDistance(site.zones[1], Vec2(10.2, 5)), 0.2, 1e-12);
  EXPECT_NEAR(ZoneSignedDistance(site.zones[0], Vec2(10.2, 5)), -0.2, 1e-12);
}

// Two shelves either side of an aisle along x at y = 5, 2 m wide.
Site AisleSite() {
  Site site;
  site.bounds_max = Vec2(20, 10);
  site.shelves.push_back({"S-south", Square(2, 2, 18, 4), 2.0});
  site.shelves.push_back({"S-north", Square(2, 6, 18, 8, true), 2.0});
  site.aisles.push_back({"A1", {{0, 5}, {20, 5}}, 2.0});
  return site;
}

TEST(NearestShelf, FindsTheShelfItsDistanceAndItsSideOfTheAisle) {
  const Site site = AisleSite();
  // (10, 5.6) is 0.4 below the north shelf's face y = 6 and 1.6 above the south one's y = 4.
  ShelfProximity p = NearestShelf(site, Vec2(10, 5.6));
  ASSERT_NE(p.shelf, nullptr);
  EXPECT_EQ(p.shelf->id, "S-north");
  EXPECT_EQ(p.index, 1);
  EXPECT_NEAR(p.distance, 0.4, 1e-12);
  EXPECT_NEAR((p.closest - Vec2(10, 6)).norm(), 0.0, 1e-12);
  ASSERT_NE(p.aisle, nullptr);
  EXPECT_EQ(p.side, 1);  // left of the aisle's +x direction
  p = NearestShelf(site, Vec2(10, 4.3));
  EXPECT_EQ(p.shelf->id, "S-south");
  EXPECT_EQ(p.side, -1);
  // Inside a shelf: distance 0, side from the shelf's centroid.
  p = NearestShelf(site, Vec2(5, 3));
  EXPECT_EQ(p.shelf->id, "S-south");
  EXPECT_EQ(p.distance, 0.0);
  EXPECT_EQ(p.side, -1);
  EXPECT_EQ(NearestShelf(Site(), Vec2(0, 0)).shelf, nullptr);
}

TEST(ProjectOntoAisle, GivesAlongTrackLateralOffsetAndDistancesToTheEnds) {
  const Aisle aisle{"A1", {{0, 5}, {20, 5}}, 2.0};
  const LaneMatch m = ProjectOntoAisle(aisle, Vec2(7, 5.8));
  ASSERT_EQ(m.aisle, &aisle);
  EXPECT_EQ(m.segment, 0);
  EXPECT_NEAR((m.projected - Vec2(7, 5)).norm(), 0.0, 1e-12);
  EXPECT_NEAR(m.along, 7.0, 1e-12);
  EXPECT_NEAR(m.lateral, 0.8, 1e-12);  // left of +x
  EXPECT_TRUE(m.within_width);         // 0.8 <= 2 / 2
  EXPECT_NEAR(m.to_segment_start, 7.0, 1e-12);
  EXPECT_NEAR(m.to_segment_end, 13.0, 1e-12);
  EXPECT_NEAR(m.to_turn, 7.0, 1e-12);  // the nearer end
  EXPECT_EQ(m.direction, Vec2(1, 0));
  const LaneMatch r = ProjectOntoAisle(aisle, Vec2(7, 3.5));
  EXPECT_NEAR(r.lateral, -1.5, 1e-12);
  EXPECT_FALSE(r.within_width);
}

TEST(ProjectOntoAisle, MeasuresAlongAnLShapedLaneAndTheDistanceToItsTurn) {
  // (0, 0) -> (10, 0) -> (10, 8): 10 m east then 8 m north.
  const Aisle aisle{"L", {{0, 0}, {10, 0}, {10, 8}}, 2.0};
  const LaneMatch m = ProjectOntoAisle(aisle, Vec2(10.5, 3));
  EXPECT_EQ(m.segment, 1);
  EXPECT_NEAR(m.along, 13.0, 1e-12);    // 10 + 3
  EXPECT_NEAR(m.lateral, -0.5, 1e-12);  // east of a northbound segment is its right
  EXPECT_NEAR(m.to_segment_start, 3.0, 1e-12);
  EXPECT_NEAR(m.to_turn, 3.0, 1e-12);  // the corner at along 10
  EXPECT_EQ(m.direction, Vec2(0, 1));
  // Beyond the end (10, 8) by 0.5: the projection is the end point, the offset 0.5.
  const LaneMatch e = ProjectOntoAisle(aisle, Vec2(10, 8.5));
  EXPECT_NEAR(e.along, 18.0, 1e-12);
  EXPECT_NEAR(std::abs(e.lateral), 0.5, 1e-12);
  EXPECT_NEAR(e.to_segment_end, 0.0, 1e-12);
}

TEST(ProjectOntoAisle, DoesNotCountAStraightInteriorVertexAsATurn) {
  const Aisle aisle{"S", {{0, 0}, {5, 0}, {20, 0.1}}, 2.0};  // 0.4 degree bend at (5, 0)
  const LaneMatch m = ProjectOntoAisle(aisle, Vec2(6, 0.2));
  EXPECT_GT(m.to_turn, 5.0);  // the ends are 6 and ~14 away; the vertex 1 m away does not count
}

// A crossing: A1 along x at y = 5, A2 along y at x = 10, both 2 m wide.
Site CrossSite() {
  Site site;
  site.bounds_max = Vec2(20, 20);
  site.aisles.push_back({"A1", {{0, 5}, {20, 5}}, 2.0});
  site.aisles.push_back({"A2", {{10, 0}, {10, 20}}, 2.0});
  return site;
}

TEST(NearestLane, PicksTheNearerCentreLineWithoutAHeading) {
  const Site site = CrossSite();
  // (10.6, 5.3): 0.3 from A1's line, 0.6 from A2's.
  const LaneMatch m = NearestLane(site, Vec2(10.6, 5.3));
  ASSERT_NE(m.aisle, nullptr);
  EXPECT_EQ(m.aisle->id, "A1");
  EXPECT_EQ(m.index, 0);
}

TEST(NearestLane, FollowsTheHeadingAtACrossing) {
  const Site site = CrossSite();
  LaneQuery q;
  q.heading = kPi / 2 + 0.1;  // heading north (slightly west)
  const LaneMatch m = NearestLane(site, Vec2(10.6, 5.3), q);
  ASSERT_NE(m.aisle, nullptr);
  EXPECT_EQ(m.aisle->id, "A2");
  EXPECT_NEAR(m.heading_error, 0.1, 1e-9);
  // Lanes are two-way: heading south matches A2 as well.
  q.heading = -kPi / 2;
  EXPECT_EQ(NearestLane(site, Vec2(10.6, 5.3), q).aisle->id, "A2");
}

TEST(NearestLane, NeverReturnsALaneThePointIsNotOn) {
  const Site site = CrossSite();
  // (15, 7): 2 from A1's line (half-width 1), 5 from A2's.
  EXPECT_EQ(NearestLane(site, Vec2(15, 7)).aisle, nullptr);
  // With a heading along A2 at a point only inside A1: still none, not A2.
  LaneQuery q;
  q.heading = kPi / 2;
  EXPECT_EQ(NearestLane(site, Vec2(15, 5.2), q).aisle, nullptr);
  // A tolerance beyond the width admits it: 2 <= 1 + 1.5.
  q = LaneQuery();
  q.max_outside = 1.5;
  EXPECT_EQ(NearestLane(site, Vec2(15, 7), q).aisle->id, "A1");
}

TEST(SegmentHitsShelf, SeesThroughAboveAndBesideButNotThroughAShelf) {
  const Shelf shelf{"S", Square(4, -1, 6, 1), 2.0};
  // Straight through at 1 m height.
  EXPECT_TRUE(SegmentHitsShelf(shelf, Vec3(0, 0, 1), Vec3(10, 0, 1)));
  // Over the top: both ends at 3 m.
  EXPECT_FALSE(SegmentHitsShelf(shelf, Vec3(0, 0, 3), Vec3(10, 0, 3)));
  // Beside it.
  EXPECT_FALSE(SegmentHitsShelf(shelf, Vec3(0, 2, 1), Vec3(10, 2, 1)));
  // Descending from 3 m at x = 0 to 1 m at x = 10: z = 3 - 0.2 x, which is 2.2 at x = 4 and 1.8 at
  // x = 6, so it enters the 2 m prism at x = 5 (z = 2): blocked.
  EXPECT_TRUE(SegmentHitsShelf(shelf, Vec3(0, 0, 3), Vec3(10, 0, 1)));
  // Descending from 5 m: z = 5 - 0.4 x is 2.6 at x = 6, still above 2 m over the footprint.
  EXPECT_FALSE(SegmentHitsShelf(shelf, Vec3(0, 0, 5), Vec3(10, 0, 1)));
  // An end inside the prism.
  EXPECT_TRUE(SegmentHitsShelf(shelf, Vec3(5, 0, 1), Vec3(5, 20, 1)));
  // Under the floor (z < 0 all along) is not blocked.
  EXPECT_FALSE(SegmentHitsShelf(shelf, Vec3(0, 0, -1), Vec3(10, 0, -1)));
}

TEST(SegmentHitsShelf, PassesThroughTheNotchOfAConcaveShelf) {
  const Shelf u{"U", UShape(true), 3.0};
  // Down the notch at x = 3 from y = 10 to y = 3: inside the U's bounding box, outside the shelf.
  EXPECT_FALSE(SegmentHitsShelf(u, Vec3(3, 10, 1), Vec3(3, 3, 1)));
  // Across the notch at y = 4 from x = 2.5 to x = 3.5 stays in free space too.
  EXPECT_FALSE(SegmentHitsShelf(u, Vec3(2.5, 4, 1), Vec3(3.5, 4, 1)));
  // Down to y = 1 reaches the base.
  EXPECT_TRUE(SegmentHitsShelf(u, Vec3(3, 10, 1), Vec3(3, 1, 1)));
}

Site LoadDemo() {
  std::ifstream in(rtls::testing::SourceFile("config/demo-warehouse.json"));
  std::ostringstream s;
  s << in.rdbuf();
  Site site;
  const Status st = ParseSite(s.str(), &site);
  EXPECT_TRUE(st.ok()) << st.message();
  return site;
}

TEST(LosIndex, AgreesWithTheBruteForceTestOnRandomLinksOfTheDemoSite) {
  const Site site = LoadDemo();
  const LosIndex index(site);
  std::mt19937_64 rng(42);
  std::uniform_real_distribution<double> ux(-5, 85), uy(-5, 55), uz(-1, 9);
  int blocked = 0;
  for (int i = 0; i < 4000; ++i) {
    const Vec3 a(ux(rng), uy(rng), uz(rng));
    const Vec3 b(ux(rng), uy(rng), uz(rng));
    int count = 0;
    int first = -1;
    for (size_t k = 0; k < site.shelves.size(); ++k) {
      if (SegmentHitsShelf(site.shelves[k], a, b)) {
        ++count;
        if (first < 0) first = static_cast<int>(k);
      }
    }
    int shelf = -1;
    ASSERT_EQ(index.Blocked(a, b, &shelf), count > 0) << i;
    ASSERT_EQ(LineOfSight(site, a, b), count == 0) << i;
    ASSERT_EQ(index.CountBlocking(a, b), count) << i;
    if (count > 0) {
      ASSERT_TRUE(SegmentHitsShelf(site.shelves[static_cast<size_t>(shelf)], a, b));
      ++blocked;
    }
  }
  // Both outcomes are exercised (about half of random links cross a 5 m rack).
  EXPECT_GT(blocked, 400);
  EXPECT_LT(blocked, 3600);
}

TEST(LosIndex, SeesAlongAnAisleButNotAcrossTheRacks) {
  const Site site = LoadDemo();
  const LosIndex index(site);
  // Along aisle A01 (x = 8) from y = 6 to y = 40 at 1 m: free.
  EXPECT_FALSE(index.Blocked(Vec3(8, 6, 1), Vec3(8, 40, 1)));
  // From aisle A01 to aisle A03 (x = 19.2) at y = 15, 1 m: through racks R01 and R02.
  EXPECT_EQ(index.CountBlocking(Vec3(8, 15, 1), Vec3(19.2, 15, 1)), 2);
  // An empty index blocks nothing.
  EXPECT_FALSE(LosIndex(Site()).Blocked(Vec3(0, 0, 0), Vec3(1, 1, 1)));
}

}  // namespace
TEST(LosIndex, CrossingsMeasureThePathInsideEachPrismAndThroughItsGoods) {
  Site site;
  site.shelves.push_back({"R", Square(2, 0, 4, 10), 5.0});
  site.shelves.push_back({"U", UShape(), 3.0});  // x 0..6, y 0..6: moved below
  for (Vec2& v : site.shelves[1].polygon) v += Vec2(10, 0);
  const LosIndex index(site);
  std::vector<ShelfCrossing> c;
  // Level at z = 1 along y = 5 from x = 0 to 20: 2 m inside R (all of it deeper than 0.5 m below
  // the top), and through the U's two arms at y = 5 (x 10..12 and 14..16): 4 m, none in the notch.
  ASSERT_EQ(index.Crossings(Vec3(0, 5, 1), Vec3(20, 5, 1), 0.5, &c), 2);
  std::sort(c.begin(), c.end(),
            [](const ShelfCrossing& a, const ShelfCrossing& b) { return a.shelf < b.shelf; });
  EXPECT_NEAR(c[0].length, 2.0, 1e-9);
  EXPECT_NEAR(c[0].deep_length, 2.0, 1e-9);
  EXPECT_NEAR(c[0].depth, 4.0, 1e-9);
  EXPECT_NEAR(c[1].length, 4.0, 1e-9);
  // Descending from z = 6 at x = 0 to z = 4 at x = 4 over R (x 2..4): inside from z = 5 (x = 2)
  // to 4 (x = 4), i.e. 2 m in x and 1 m in z: sqrt(5) m; the goods below 4.5 m from x = 3: half.
  ASSERT_EQ(index.Crossings(Vec3(0, 5, 6), Vec3(4, 5, 4), 0.5, &c), 1);
  EXPECT_NEAR(c[0].length, std::sqrt(5.0), 1e-9);
  EXPECT_NEAR(c[0].deep_length, 0.5 * std::sqrt(5.0), 1e-9);
  EXPECT_NEAR(c[0].depth, 1.0, 1e-9);
  // Over the top: nothing.
  EXPECT_EQ(index.Crossings(Vec3(0, 5, 5.5), Vec3(20, 5, 5.5), 0.5, &c), 0);
  EXPECT_TRUE(c.empty());
}

}  // namespace rtls::core
