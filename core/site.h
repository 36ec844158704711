// The site model (CONTRACT.md section 1): anchors, shelves, aisles, zones, tags, radio settings.
// Parsed from the site file's text by ParseSite (site.cc); geometry queries live in
// site_geometry.h.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/types.h"

namespace rtls::core {

struct Anchor {
  std::string id;
  Vec3 pos = Vec3::Zero();
  double bias = 0.0;  // range bias (antenna delay) in metres, subtracted from measured ranges
  // Optional `"surveyed": true`: the position was measured (total station, laser): the anchors'
  // self-survey holds it fixed; three or more of them fix its frame (docs/anchors.md).
  bool surveyed = false;
};

struct Shelf {
  std::string id;
  std::vector<Vec2> polygon;  // footprint, any orientation, not self-intersecting
  double height = 0.0;        // the prism spans z in [0, height]
  // Optional: the heights (m above the floor) of the shelf's storage levels, ascending, the first
  // >= 0 and each below `height`; level k holds what stands at or above levels[k] (minus a small
  // tolerance) and below levels[k + 1]. Empty: the shelf lists no levels (an item's level is null).
  std::vector<double> levels = {};
};

struct Aisle {
  std::string id;
  std::vector<Vec2> polyline;  // centre line
  double width = 0.0;
};

struct Zone {
  std::string id;
  std::string name;
  std::vector<Vec2> polygon;
  // What the site requires of the zone (optional `requirement: {"cep95": M}`, m): the map ranks
  // zones by how far they are from it (docs/api-extensions.md).
  std::optional<double> requirement_cep95;
};

enum class TagKind { kAgv, kItem, kPerson, kReference, kUnknown };
const char* TagKindName(TagKind kind);  // "agv", "item", "person", "reference", "unknown"
// The kind named `name` ("agv", "item", "person", "reference", "unknown"), or nullopt.
std::optional<TagKind> TagKindFromName(std::string_view name);

struct TagInfo {
  std::string id;
  TagKind kind = TagKind::kUnknown;
  std::optional<double> height;  // solved in 2D at this height when set
  std::optional<Vec3> pos;       // surveyed position of a reference tag
};

enum class RadioMode { kTwr, kTdoa };
const char* RadioModeName(RadioMode mode);  // "twr", "tdoa"

struct Radio {
  RadioMode mode = RadioMode::kTwr;
  double range_sigma = 0.05;  // m, one range's standard deviation
  double tdoa_sigma = 0.05;   // m, one range difference's standard deviation
};

struct Site {
  std::string name;
  Vec2 bounds_min = Vec2::Zero();
  Vec2 bounds_max = Vec2::Zero();
  double tag_height = 1.0;
  // v1.1: with every anchor at about one height, tags are below them unless this is set.
  bool tags_above_anchors = false;
  std::vector<Anchor> anchors;
  std::vector<Shelf> shelves;
  std::vector<Aisle> aisles;
  std::vector<Zone> zones;
  std::vector<TagInfo> tags;
  Radio radio;

  // Index into anchors / tags by id, or -1.
  int AnchorIndex(const std::string& id) const;
  const TagInfo* FindTag(const std::string& id) const;
};

// True for the contract's ids: 1-64 characters of [A-Za-z0-9._:-].
bool IsValidId(std::string_view id);

// Parses the site file's text (CONTRACT.md section 1) into `site` and validates it (ValidateSite).
// On error `site` is left unchanged and the message starts with the JSON path of the bad value,
// e.g. "anchors[2].pos: expected 3 numbers". Unknown keys are ignored (forward compatible).
// Never throws for bad input.
Status ParseSite(std::string_view json_text, Site* site);

// Semantic checks of a site built in code or edited at run time (the paths index the vectors as
// the file would): ids valid and unique per kind, finite numbers, bounds min < max, >= 3 anchors,
// polygons >= 3 points, polylines >= 2 points, widths and heights > 0, reference tags with `pos`.
Status ValidateSite(const Site& site);

// The site in the file's schema (what GET /api/v1/site returns); ParseSite(SiteToJson(s)) == s.
// Compact JSON; `indent` >= 0 pretty-prints with that many spaces.
std::string SiteToJson(const Site& site, int indent = -1);

}  // namespace rtls::core
