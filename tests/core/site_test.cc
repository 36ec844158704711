// The site file's parser and encoder (CONTRACT.md section 1), and the committed sites in config/.
#include "core/site.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "core/site_geometry.h"
#include "test_util.h"

namespace rtls::core {
namespace {

std::string ReadText(const std::string& relative) {
  std::ifstream in(rtls::testing::SourceFile(relative), std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// The example of CONTRACT.md section 1, with a third anchor so that it validates.
constexpr const char* kContractExample = R"({
  "name": "agri-warehouse",
  "bounds": {"min": [0, 0], "max": [60, 46]},
  "tag_height": 1.0,
  "anchors": [{"id": "BS1", "pos": [0, 0, 3.0]}, {"id": "BS2", "pos": [50, 0, 3.0]},
              {"id": "BS3", "pos": [25, 43.3, 3.0], "bias": 0.12}],
  "shelves": [{"id": "R01", "polygon": [[2, 4], [40, 4], [40, 5.2], [2, 5.2]], "height": 4.5}],
  "aisles":  [{"id": "A01", "polyline": [[2, 3], [40, 3]], "width": 2.8}],
  "zones":   [{"id": "Z1", "name": "Rows 1-6", "polygon": [[0, 0], [30, 0], [30, 23], [0, 23]]}],
  "tags": [
    {"id": "agv-1", "kind": "agv", "height": 0.6},
    {"id": "pallet-0042", "kind": "item"},
    {"id": "ref-1", "kind": "reference", "pos": [5.8, 9.95, 1.0]}
  ],
  "radio": {"mode": "twr", "range_sigma": 0.03, "tdoa_sigma": 0.05}
})";

TEST(ParseSite, ReadsEveryFieldOfTheContractExample) {
  Site site;
  const Status s = ParseSite(kContractExample, &site);
  ASSERT_TRUE(s.ok()) << s.message();
  EXPECT_EQ(site.name, "agri-warehouse");
  EXPECT_EQ(site.bounds_max, Vec2(60, 46));
  EXPECT_DOUBLE_EQ(site.tag_height, 1.0);
  ASSERT_EQ(site.anchors.size(), 3u);
  EXPECT_EQ(site.anchors[2].pos, Vec3(25, 43.3, 3.0));
  EXPECT_DOUBLE_EQ(site.anchors[2].bias, 0.12);
  EXPECT_DOUBLE_EQ(site.anchors[0].bias, 0.0);
  ASSERT_EQ(site.shelves.size(), 1u);
  EXPECT_EQ(site.shelves[0].polygon.size(), 4u);
  EXPECT_DOUBLE_EQ(site.shelves[0].height, 4.5);
  ASSERT_EQ(site.aisles.size(), 1u);
  EXPECT_DOUBLE_EQ(site.aisles[0].width, 2.8);
  ASSERT_EQ(site.zones.size(), 1u);
  EXPECT_EQ(site.zones[0].name, "Rows 1-6");
  ASSERT_EQ(site.tags.size(), 3u);
  EXPECT_EQ(site.tags[0].kind, TagKind::kAgv);
  EXPECT_EQ(site.tags[0].height, 0.6);
  EXPECT_EQ(site.tags[1].kind, TagKind::kItem);
  EXPECT_FALSE(site.tags[1].height.has_value());
  EXPECT_EQ(site.tags[2].kind, TagKind::kReference);
  ASSERT_TRUE(site.tags[2].pos.has_value());
  EXPECT_EQ(*site.tags[2].pos, Vec3(5.8, 9.95, 1.0));
  EXPECT_EQ(site.radio.mode, RadioMode::kTwr);
  EXPECT_DOUBLE_EQ(site.radio.range_sigma, 0.03);
  EXPECT_EQ(site.AnchorIndex("BS2"), 1);
  EXPECT_EQ(site.AnchorIndex("nope"), -1);
  ASSERT_NE(site.FindTag("ref-1"), nullptr);
}

TEST(ParseSite, IgnoresUnknownKeysAtEveryLevel) {
  Site site;
  const Status s = ParseSite(R"({"bounds": {"min": [0, 0], "max": [1, 1], "unit": "m"},
    "future": {"x": 1}, "notes": "hello",
    "anchors": [{"id": "a", "pos": [0, 0, 1], "vendor": "x"}, {"id": "b", "pos": [1, 0, 1]},
                {"id": "c", "pos": [0, 1, 1]}],
    "radio": {"mode": "tdoa", "channel": 5}})",
                             &site);
  ASSERT_TRUE(s.ok()) << s.message();
  EXPECT_EQ(site.radio.mode, RadioMode::kTdoa);
  // Absent radio sigmas keep their defaults.
  EXPECT_DOUBLE_EQ(site.radio.range_sigma, Radio().range_sigma);
}

TEST(ParseSite, AcceptsATwoNumberPosAtTheTagsHeight) {
  Site site;
  const Status s = ParseSite(R"({"bounds": {"min": [0, 0], "max": [9, 9]}, "tag_height": 1.5,
    "anchors": [{"id": "a", "pos": [0, 0, 3]}, {"id": "b", "pos": [9, 0, 3]}, {"id": "c", "pos": [0, 9, 3]}],
    "tags": [{"id": "r1", "kind": "reference", "pos": [1, 2]},
             {"id": "r2", "kind": "reference", "height": 0.4, "pos": [3, 4]}]})",
                             &site);
  ASSERT_TRUE(s.ok()) << s.message();
  // r1 takes the site's tag_height 1.5, r2 its own height 0.4.
  EXPECT_EQ(*site.tags[0].pos, Vec3(1, 2, 1.5));
  EXPECT_EQ(*site.tags[1].pos, Vec3(3, 4, 0.4));
}

// v1.1: the tags' side of a plane of anchors; false unless the site says so, kept by SiteToJson.
TEST(ParseSite, ReadsTagsAboveAnchorsAndWritesItBack) {
  const std::string text = R"({"bounds": {"min": [0, 0], "max": [9, 9]}, "tags_above_anchors": true,
      "anchors": [{"id": "a", "pos": [0, 0, 0]}, {"id": "b", "pos": [9, 0, 0]},
                  {"id": "c", "pos": [0, 9, 0]}, {"id": "d", "pos": [9, 9, 0]}]})";
  Site site;
  ASSERT_TRUE(ParseSite(text, &site).ok());
  EXPECT_TRUE(site.tags_above_anchors);
  Site back;
  ASSERT_TRUE(ParseSite(SiteToJson(site), &back).ok());
  EXPECT_TRUE(back.tags_above_anchors);
  site.tags_above_anchors = false;
  EXPECT_EQ(SiteToJson(site).find("tags_above_anchors"), std::string::npos);
}

TEST(ParseSite, LeavesTheSiteUnchangedOnError) {
  Site site;
  site.name = "before";
  EXPECT_FALSE(
      ParseSite(R"({"bounds": {"min": [0, 0], "max": [1, 1]}, "anchors": []})", &site).ok());
  EXPECT_EQ(site.name, "before");
}

struct BrokenCase {
  const char* text;
  const char* expected;  // the start of the error message: the JSON path and the reason
};

TEST(ParseSite, NamesTheJsonPathOfEveryInlineError) {
  const char* kAnchors =
      R"("anchors": [{"id": "a", "pos": [0, 0, 3]}, {"id": "b", "pos": [9, 0, 3]}, {"id": "c", "pos": [0, 9, 3]}])";
  const std::string head = std::string(R"({"bounds": {"min": [0, 0], "max": [9, 9]}, )") + kAnchors;
  // Strings, not pointers: several texts are built from temporaries.
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"[1, 2]", "site: expected a JSON object"},
      {"{\"bounds\": ", "site: invalid JSON"},
      {R"({"anchors": []})", "bounds: missing"},
      {R"({"bounds": {"min": [0, 0], "max": [9, 9]}})", "anchors: missing"},
      {R"({"bounds": {"min": [0], "max": [9, 9]}, "anchors": []})",
       "bounds.min: expected 2 numbers"},
      {R"({"bounds": {"min": [0, 0], "max": [9, 9]}, "anchors": {}})",
       "anchors: expected an array"},
      {R"({"bounds": {"min": [0, 0], "max": [9, 9]}, "anchors": [{"id": "a", "pos": [0, "x", 3]}]})",
       "anchors[0].pos: expected 3 numbers"},
      {R"({"bounds": {"min": [0, 0], "max": [9, 9]}, "anchors": [{"pos": [0, 0, 3]}]})",
       "anchors[0].id: missing"},
      {R"({"bounds": {"min": [0, 0], "max": [9, 9]}, "anchors": [{"id": 7, "pos": [0, 0, 3]}]})",
       "anchors[0].id: expected a string"},
      {R"({"bounds": {"min": [0, 0], "max": [9, 9]}, "anchors": [{"id": "a", "pos": [1e999, 0, 3]}]})",
       "site: invalid JSON"},  // the JSON library refuses a number that overflows a double
      {(head + R"(, "tag_height": "high"})"), "tag_height: expected a number"},
      {(head + R"(, "tags_above_anchors": 1})"), "tags_above_anchors: expected true or false"},
      {(head + R"(, "shelves": [{"id": "s", "polygon": [[0, 0], [1, 0], [1, 1]]}]})"),
       "shelves[0].height: missing"},
      {(head + R"(, "shelves": [{"id": "s", "polygon": [[0, 0], [1, 0], [1, 1]], "height": 0}]})"),
       "shelves[0].height: expected a positive finite number"},
      {(head + R"(, "shelves": [{"id": "s", "polygon": [[0, 0], [1, 0], [2, 0]], "height": 1}]})"),
       "shelves[0].polygon: the polygon has no area"},
      {(head +
        R"(, "shelves": [{"id": "s", "polygon": [[0, 0], [1, 0], [1, 1]], "height": 5, "levels": 1.2}]})"),
       "shelves[0].levels: expected an array of heights"},
      {(head +
        R"(, "shelves": [{"id": "s", "polygon": [[0, 0], [1, 0], [1, 1]], "height": 5, "levels": [0, "x"]}]})"),
       "shelves[0].levels[1]: expected a number"},
      {(head +
        R"(, "shelves": [{"id": "s", "polygon": [[0, 0], [1, 0], [1, 1]], "height": 5, "levels": [0, 2, 1.5]}]})"),
       "shelves[0].levels[2]: expected heights in ascending order"},
      {(head +
        R"(, "shelves": [{"id": "s", "polygon": [[0, 0], [1, 0], [1, 1]], "height": 5, "levels": [-0.1]}]})"),
       "shelves[0].levels[0]: expected a height >= 0 and below the shelf's height"},
      {(head +
        R"(, "shelves": [{"id": "s", "polygon": [[0, 0], [1, 0], [1, 1]], "height": 5, "levels": [0, 5]}]})"),
       "shelves[0].levels[1]: expected a height >= 0 and below the shelf's height"},
      {(head + R"(, "aisles": [{"id": "a", "polyline": [[0, 0]], "width": 1}]})"),
       "aisles[0].polyline: a polyline needs at least 2 points"},
      {(head + R"(, "aisles": [{"id": "a", "polyline": [[0, 0], [0, 0]], "width": 1}]})"),
       "aisles[0].polyline[1]: repeats the previous point"},
      {(head + R"(, "aisles": [{"id": "a", "polyline": [[0, 0], [1, 0]], "width": -1}]})"),
       "aisles[0].width: expected a positive finite number"},
      {(head + R"(, "zones": [{"id": "z", "polygon": [[0, 0], [1, 0], [1, 1]], "name": 3}]})"),
       "zones[0].name: expected a string"},
      {(head + R"(, "tags": [{"id": "", "kind": "agv"}]})"), "tags[0].id: invalid id ''"},
      {(head + R"(, "tags": [{"id": "t", "kind": "agv"}, {"id": "t", "kind": "item"}]})"),
       "tags[1].id: duplicate id 't'"},
      {(head + R"(, "tags": [{"id": "r", "kind": "reference"}]})"),
       "tags[0].pos: a reference tag needs its surveyed pos"},
      {(head + R"(, "tags": [{"id": "r", "kind": "agv", "height": null}]})"),
       "tags[0].height: expected a number"},
      {(head + R"(, "radio": {"mode": "aoa"}})"), "radio.mode: unknown mode 'aoa'"},
      {(head + R"(, "radio": {"tdoa_sigma": 0}})"),
       "radio.tdoa_sigma: expected a positive finite number"},
  };
  for (const auto& [text, expected] : cases) {
    Site site;
    const Status s = ParseSite(text, &site);
    ASSERT_FALSE(s.ok()) << text;
    EXPECT_EQ(s.message().rfind(expected, 0), 0u)
        << "text: " << text << "\nmessage: " << s.message() << "\nexpected: " << expected;
  }
}

TEST(ParseSite, RefusesIdsOutsideTheContractAlphabet) {
  EXPECT_TRUE(IsValidId("agv-1"));
  EXPECT_TRUE(IsValidId("A.b_c:d-9"));
  EXPECT_TRUE(IsValidId(std::string(64, 'x')));
  EXPECT_FALSE(IsValidId(std::string(65, 'x')));
  EXPECT_FALSE(IsValidId(""));
  EXPECT_FALSE(IsValidId("a b"));
  EXPECT_FALSE(IsValidId("a/b"));
  EXPECT_FALSE(IsValidId("\xc3\xa9"));
}

TEST(ParseSite, NamesThePathOfEachBrokenFileInTestData) {
  const BrokenCase cases[] = {
      {"anchor_pos_two_numbers", "anchors[2].pos: expected 3 numbers"},
      {"duplicate_tag_id", "tags[5].id: duplicate id 'agv-1'"},
      {"duplicate_anchor_id", "anchors[1].id: duplicate id 'A1'"},
      {"reference_without_pos", "tags[1].pos: a reference tag needs its surveyed pos"},
      {"shelf_polygon_two_points", "shelves[0].polygon: a polygon needs at least 3 points"},
      {"shelf_height_string", "shelves[0].height: expected a number"},
      {"aisle_zero_width", "aisles[1].width: expected a positive finite number"},
      {"zone_id_with_space", "zones[0].id: invalid id 'zone one'"},
      {"two_anchors", "anchors: at least 3 anchors are needed, got 2"},
      {"bowtie_zone", "zones[0].polygon: edges 0 and 2 cross"},
      {"unknown_tag_kind", "tags[2].kind: unknown kind 'forklift'"},
      {"negative_range_sigma", "radio.range_sigma: expected a positive finite number"},
      {"empty_bounds", "bounds: min must be below max"},
      {"truncated", "site: invalid JSON"},
  };
  for (const BrokenCase& c : cases) {
    const std::string text = ReadText(std::string("tests/data/sites/") + c.text + ".json");
    ASSERT_FALSE(text.empty()) << c.text;
    Site site;
    const Status s = ParseSite(text, &site);
    ASSERT_FALSE(s.ok()) << c.text;
    EXPECT_EQ(s.message().rfind(c.expected, 0), 0u)
        << c.text << ": " << s.message() << "\nexpected: " << c.expected;
  }
  Site site;
  const Status s = ParseSite(ReadText("tests/data/sites/valid_base.json"), &site);
  EXPECT_TRUE(s.ok()) << "the broken files' common base must itself be valid: " << s.message();
}

TEST(ValidateSite, ChecksASiteBuiltInCode) {
  Site site;
  site.bounds_max = Vec2(10, 10);
  site.anchors = {
      {"a", Vec3(0, 0, 3), 0.0}, {"b", Vec3(10, 0, 3), 0.0}, {"c", Vec3(0, 10, 3), 0.0}};
  EXPECT_TRUE(ValidateSite(site).ok());
  site.anchors[1].pos.x() = std::nan("");
  EXPECT_EQ(ValidateSite(site).message().rfind("anchors[1].pos", 0), 0u);
}

// Field-by-field equality of two sites (Eigen vectors compared exactly: the encoder writes the
// shortest representation that reads back to the same double).
void ExpectSameSite(const Site& a, const Site& b) {
  EXPECT_EQ(a.name, b.name);
  EXPECT_EQ(a.bounds_min, b.bounds_min);
  EXPECT_EQ(a.bounds_max, b.bounds_max);
  EXPECT_EQ(a.tag_height, b.tag_height);
  ASSERT_EQ(a.anchors.size(), b.anchors.size());
  for (size_t i = 0; i < a.anchors.size(); ++i) {
    EXPECT_EQ(a.anchors[i].id, b.anchors[i].id);
    EXPECT_EQ(a.anchors[i].pos, b.anchors[i].pos);
    EXPECT_EQ(a.anchors[i].bias, b.anchors[i].bias);
  }
  ASSERT_EQ(a.shelves.size(), b.shelves.size());
  for (size_t i = 0; i < a.shelves.size(); ++i) {
    EXPECT_EQ(a.shelves[i].id, b.shelves[i].id);
    EXPECT_EQ(a.shelves[i].polygon, b.shelves[i].polygon);
    EXPECT_EQ(a.shelves[i].height, b.shelves[i].height);
  }
  ASSERT_EQ(a.aisles.size(), b.aisles.size());
  for (size_t i = 0; i < a.aisles.size(); ++i) {
    EXPECT_EQ(a.aisles[i].id, b.aisles[i].id);
    EXPECT_EQ(a.aisles[i].polyline, b.aisles[i].polyline);
    EXPECT_EQ(a.aisles[i].width, b.aisles[i].width);
  }
  ASSERT_EQ(a.zones.size(), b.zones.size());
  for (size_t i = 0; i < a.zones.size(); ++i) {
    EXPECT_EQ(a.zones[i].id, b.zones[i].id);
    EXPECT_EQ(a.zones[i].name, b.zones[i].name);
    EXPECT_EQ(a.zones[i].polygon, b.zones[i].polygon);
  }
  ASSERT_EQ(a.tags.size(), b.tags.size());
  for (size_t i = 0; i < a.tags.size(); ++i) {
    EXPECT_EQ(a.tags[i].id, b.tags[i].id);
    EXPECT_EQ(a.tags[i].kind, b.tags[i].kind);
    EXPECT_EQ(a.tags[i].height, b.tags[i].height);
    EXPECT_EQ(a.tags[i].pos.has_value(), b.tags[i].pos.has_value());
    if (a.tags[i].pos && b.tags[i].pos) {
      EXPECT_EQ(*a.tags[i].pos, *b.tags[i].pos);
    }
  }
  EXPECT_EQ(a.radio.mode, b.radio.mode);
  EXPECT_EQ(a.radio.range_sigma, b.radio.range_sigma);
  EXPECT_EQ(a.radio.tdoa_sigma, b.radio.tdoa_sigma);
}

TEST(SiteToJson, RoundTripsTheContractExampleExactly) {
  Site site;
  ASSERT_TRUE(ParseSite(kContractExample, &site).ok());
  const std::string json = SiteToJson(site);
  Site again;
  const Status s = ParseSite(json, &again);
  ASSERT_TRUE(s.ok()) << s.message() << "\n" << json;
  ExpectSameSite(site, again);
  // Encoding is a function of the site: the second encoding is byte-identical.
  EXPECT_EQ(SiteToJson(again), json);
  // Pretty-printed output reads back the same too.
  Site pretty;
  ASSERT_TRUE(ParseSite(SiteToJson(site, 2), &pretty).ok());
  ExpectSameSite(site, pretty);
}

TEST(ParseSite, ReadsAShelfsLevelsAndWritesThemBack) {
  Site site;
  const Status s = ParseSite(R"({"bounds": {"min": [0, 0], "max": [9, 9]},
      "anchors": [{"id": "a", "pos": [0, 0, 3]}, {"id": "b", "pos": [9, 0, 3]}, {"id": "c", "pos": [0, 9, 3]}],
      "shelves": [{"id": "s", "polygon": [[0, 0], [1, 0], [1, 1]], "height": 5, "levels": [0, 1.2, 2.4]},
                  {"id": "t", "polygon": [[2, 0], [3, 0], [3, 1]], "height": 2}]})",
                             &site);
  ASSERT_TRUE(s.ok()) << s.message();
  ASSERT_EQ(site.shelves.size(), 2u);
  EXPECT_EQ(site.shelves[0].levels, (std::vector<double>{0.0, 1.2, 2.4}));
  EXPECT_TRUE(site.shelves[1].levels.empty());
  Site again;
  ASSERT_TRUE(ParseSite(SiteToJson(site), &again).ok());
  EXPECT_EQ(again.shelves[0].levels, site.shelves[0].levels);
  EXPECT_TRUE(again.shelves[1].levels.empty());
  // A shelf without levels writes none (the file stays as it was).
  EXPECT_EQ(SiteToJson(site).find("levels"), SiteToJson(site).rfind("levels"));
}

TEST(SiteToJson, RoundTripsAwkwardDoubles) {
  Site site;
  ASSERT_TRUE(ParseSite(kContractExample, &site).ok());
  site.anchors[0].pos = Vec3(0.1 + 0.2, 1.0 / 3.0, 1e-7);
  site.radio.range_sigma = 0.030000000000000002;
  Site again;
  ASSERT_TRUE(ParseSite(SiteToJson(site), &again).ok());
  ExpectSameSite(site, again);
}

// --- The committed sites ---

Site LoadConfig(const std::string& name) {
  Site site;
  const std::string text = ReadText("config/" + name);
  EXPECT_FALSE(text.empty()) << "config/" << name << " not readable";
  const Status s = ParseSite(text, &site);
  EXPECT_TRUE(s.ok()) << "config/" << name << ": " << s.message();
  return site;
}

// Every reference tag stands in free space (in no shelf), inside the bounds.
void ExpectReferencesInFreeSpace(const Site& site) {
  for (const TagInfo& t : site.tags) {
    if (t.kind != TagKind::kReference) continue;
    const Vec2 p(t.pos->x(), t.pos->y());
    EXPECT_GE(p.x(), site.bounds_min.x()) << t.id;
    EXPECT_LE(p.y(), site.bounds_max.y()) << t.id;
    for (const Shelf& s : site.shelves)
      EXPECT_FALSE(PointInPolygon(s.polygon, p)) << t.id << " in " << s.id;
  }
}

void ExpectRoundTrip(const Site& site) {
  Site again;
  ASSERT_TRUE(ParseSite(SiteToJson(site), &again).ok());
  ExpectSameSite(site, again);
}

TEST(ConfigSites, AgriWarehouseHasThePapersAnchorsTestPointsAndRows) {
  const Site site = LoadConfig("agri-warehouse.json");
  EXPECT_EQ(site.bounds_max, Vec2(60, 46));
  ASSERT_EQ(site.anchors.size(), 3u);
  EXPECT_EQ(site.anchors[0].pos.head<2>(), Vec2(0, 0));
  EXPECT_EQ(site.anchors[1].pos.head<2>(), Vec2(50, 0));
  EXPECT_EQ(site.anchors[2].pos.head<2>(), Vec2(25, 43.3));
  EXPECT_EQ(site.shelves.size(), 24u);
  EXPECT_EQ(site.aisles.size(), 9u);
  EXPECT_GE(site.zones.size(), 3u);
  // The five static test points of table 2, as reference tags, each on an aisle (within its width).
  const Vec2 points[] = {{5.8, 9.95}, {22.25, 9.95}, {22.25, 5.1}, {14.026, 11.0}, {14.026, 5.7}};
  int found = 0;
  for (const TagInfo& t : site.tags) {
    if (t.kind != TagKind::kReference) continue;
    const Vec2 p(t.pos->x(), t.pos->y());
    for (const Vec2& q : points) found += (p - q).norm() < 1e-9 ? 1 : 0;
    EXPECT_NE(NearestLane(site, p).aisle, nullptr) << t.id << " is on no aisle";
  }
  EXPECT_EQ(found, 5);
  ExpectReferencesInFreeSpace(site);
  ExpectRoundTrip(site);
}

TEST(ConfigSites, HoneycombKeepsThePapersTriangleAndAddsAnchorsOnALattice) {
  const Site site = LoadConfig("agri-warehouse-honeycomb.json");
  ASSERT_GE(site.anchors.size(), 10u);
  EXPECT_EQ(site.anchors[0].pos.head<2>(), Vec2(0, 0));
  EXPECT_EQ(site.anchors[1].pos.head<2>(), Vec2(50, 0));
  EXPECT_EQ(site.anchors[2].pos.head<2>(), Vec2(25, 43.3));
  // Honeycomb: every anchor's nearest neighbour is one lattice side (50/3 m) away, to the rounding
  // of the file's 4 decimals (and the 43.3 of the paper against 43.30127 of the lattice).
  for (size_t i = 0; i < site.anchors.size(); ++i) {
    double nearest = 1e9;
    for (size_t j = 0; j < site.anchors.size(); ++j) {
      if (i != j) nearest = std::min(nearest, (site.anchors[i].pos - site.anchors[j].pos).norm());
    }
    EXPECT_NEAR(nearest, 50.0 / 3.0, 0.01) << site.anchors[i].id;
  }
  EXPECT_EQ(site.shelves.size(), 24u);
  ExpectRoundTrip(site);
}

TEST(ConfigSites, GreenhouseHasThePapersAnchorsAndEightPointsBetweenRows) {
  const Site site = LoadConfig("greenhouse.json");
  ASSERT_EQ(site.anchors.size(), 3u);
  EXPECT_EQ(site.anchors[0].pos, Vec3(0.1, 0.1, 2.4));
  EXPECT_EQ(site.anchors[1].pos, Vec3(25, 0, 2.4));
  EXPECT_EQ(site.anchors[2].pos, Vec3(12, 10, 2.4));
  EXPECT_EQ(site.radio.mode, RadioMode::kTdoa);
  int refs = 0;
  int agvs = 0;
  for (const TagInfo& t : site.tags) {
    refs += t.kind == TagKind::kReference ? 1 : 0;
    agvs += t.kind == TagKind::kAgv ? 1 : 0;
  }
  EXPECT_EQ(refs, 8);
  EXPECT_GE(agvs, 1);
  // Rows 10.2 m long and 0.6 m wide: each row's footprint is a 10.2 x 0.6 rectangle (area 6.12).
  for (const Shelf& s : site.shelves)
    EXPECT_NEAR(std::abs(PolygonSignedArea(s.polygon)), 6.12, 1e-9) << s.id;
  ExpectReferencesInFreeSpace(site);
  ExpectRoundTrip(site);
}

TEST(ConfigSites, DemoWarehouseIsRichEnoughForTheLiveDemo) {
  const Site site = LoadConfig("demo-warehouse.json");
  EXPECT_GE(site.anchors.size(), 12u);
  double zmin = 1e9;
  double zmax = -1e9;
  for (const Anchor& a : site.anchors) {
    zmin = std::min(zmin, a.pos.z());
    zmax = std::max(zmax, a.pos.z());
  }
  EXPECT_GE(zmin, 6.0);
  EXPECT_LE(zmax, 8.0);
  EXPECT_GT(zmax - zmin, 1.0) << "varied heights, so that 3D is possible";
  EXPECT_EQ(site.zones.size(), 8u);
  int agvs = 0;
  int items = 0;
  int refs = 0;
  int people = 0;
  for (const TagInfo& t : site.tags) {
    agvs += t.kind == TagKind::kAgv ? 1 : 0;
    items += t.kind == TagKind::kItem ? 1 : 0;
    refs += t.kind == TagKind::kReference ? 1 : 0;
    people += t.kind == TagKind::kPerson ? 1 : 0;
  }
  EXPECT_EQ(agvs, 10);
  EXPECT_EQ(items, 200);
  EXPECT_GE(refs, 3);
  EXPECT_GE(people, 1);
  // Every reference tag is in some zone, and the zones do not overlap at the references.
  for (const TagInfo& t : site.tags) {
    if (t.kind != TagKind::kReference) continue;
    const Vec2 p(t.pos->x(), t.pos->y());
    int in = 0;
    for (const Zone& z : site.zones) in += PointInPolygon(z.polygon, p) ? 1 : 0;
    EXPECT_EQ(in, 1) << t.id;
  }
  ExpectReferencesInFreeSpace(site);
  ExpectRoundTrip(site);
}

}  // namespace
}  // namespace rtls::core
