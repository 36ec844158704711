#include "core/site.h"

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <utility>

namespace rtls::core {
namespace {

using Json = nlohmann::json;
using OrderedJson = nlohmann::ordered_json;

// Polygons up to this many vertices are checked for crossing edges (O(n^2)); bigger ones are rare
// in a site file and only checked for their size.
constexpr size_t kMaxCheckedPolygon = 256;

std::string Quote(std::string_view s) {
  std::string out = "'";
  out.append(s.substr(0, 80));
  if (s.size() > 80) out += "...";
  out += "'";
  return out;
}

std::string Index(const std::string& path, size_t i) {
  return path + "[" + std::to_string(i) + "]";
}

Status Err(const std::string& path, const std::string& what) {
  return Status::Error(path + ": " + what);
}

// A finite JSON number into *out.
Status ReadNumber(const Json& v, const std::string& path, double* out) {
  if (!v.is_number()) return Err(path, "expected a number");
  const double d = v.get<double>();
  if (!std::isfinite(d)) return Err(path, "expected a finite number");
  *out = d;
  return Status::Ok();
}

// An array of exactly `n` finite numbers.
Status ReadFixed(const Json& v, const std::string& path, size_t n, double* out) {
  const std::string expected = "expected " + std::to_string(n) + " numbers";
  if (!v.is_array() || v.size() != n) return Err(path, expected);
  for (size_t i = 0; i < n; ++i) {
    if (!v[i].is_number()) return Err(path, expected);
    out[i] = v[i].get<double>();
    if (!std::isfinite(out[i])) return Err(Index(path, i), "expected a finite number");
  }
  return Status::Ok();
}

Status ReadVec2(const Json& v, const std::string& path, Vec2* out) {
  double xy[2] = {0.0, 0.0};
  Status s = ReadFixed(v, path, 2, xy);
  if (s) *out = Vec2(xy[0], xy[1]);
  return s;
}

Status ReadVec3(const Json& v, const std::string& path, Vec3* out) {
  double xyz[3] = {0.0, 0.0, 0.0};
  Status s = ReadFixed(v, path, 3, xyz);
  if (s) *out = Vec3(xyz[0], xyz[1], xyz[2]);
  return s;
}

Status ReadPoints(const Json& v, const std::string& path, std::vector<Vec2>* out) {
  if (!v.is_array()) return Err(path, "expected an array of [x, y] points");
  out->clear();
  out->reserve(v.size());
  for (size_t i = 0; i < v.size(); ++i) {
    Vec2 p = Vec2::Zero();
    if (Status s = ReadVec2(v[i], Index(path, i), &p); !s) return s;
    out->push_back(p);
  }
  return Status::Ok();
}

Status ReadString(const Json& v, const std::string& path, std::string* out) {
  if (!v.is_string()) return Err(path, "expected a string");
  *out = v.get<std::string>();
  return Status::Ok();
}

// obj[key] or nullptr; obj must be an object.
const Json* Find(const Json& obj, const char* key) {
  auto it = obj.find(key);
  return it == obj.end() ? nullptr : &*it;
}

Status RequireObject(const Json& v, const std::string& path) {
  if (!v.is_object()) return Err(path, "expected an object");
  return Status::Ok();
}

Status ReadId(const Json& obj, const std::string& path, std::string* id) {
  const Json* v = Find(obj, "id");
  if (v == nullptr) return Err(path + ".id", "missing");
  return ReadString(*v, path + ".id", id);  // validity is checked by ValidateSite
}

// The array under `key` (absent: empty, unless required).
Status ArrayOf(const Json& root, const char* key, bool required, const Json** out) {
  *out = Find(root, key);
  if (*out == nullptr) {
    if (required) return Err(key, "missing");
    return Status::Ok();
  }
  if (!(*out)->is_array()) return Err(key, "expected an array");
  return Status::Ok();
}

Status ParseAnchors(const Json& root, Site* site) {
  const Json* arr = nullptr;
  if (Status s = ArrayOf(root, "anchors", true, &arr); !s) return s;
  for (size_t i = 0; i < arr->size(); ++i) {
    const std::string path = Index("anchors", i);
    const Json& a = (*arr)[i];
    if (Status s = RequireObject(a, path); !s) return s;
    Anchor anchor;
    if (Status s = ReadId(a, path, &anchor.id); !s) return s;
    const Json* pos = Find(a, "pos");
    if (pos == nullptr) return Err(path + ".pos", "missing");
    if (Status s = ReadVec3(*pos, path + ".pos", &anchor.pos); !s) return s;
    if (const Json* bias = Find(a, "bias")) {
      if (Status s = ReadNumber(*bias, path + ".bias", &anchor.bias); !s) return s;
    }
    if (const Json* surveyed = Find(a, "surveyed")) {
      if (!surveyed->is_boolean()) return Err(path + ".surveyed", "expected true or false");
      anchor.surveyed = surveyed->get<bool>();
    }
    site->anchors.push_back(std::move(anchor));
  }
  return Status::Ok();
}

Status ParseShelves(const Json& root, Site* site) {
  const Json* arr = nullptr;
  if (Status s = ArrayOf(root, "shelves", false, &arr); !s || arr == nullptr) return s;
  for (size_t i = 0; i < arr->size(); ++i) {
    const std::string path = Index("shelves", i);
    const Json& j = (*arr)[i];
    if (Status s = RequireObject(j, path); !s) return s;
    Shelf shelf;
    if (Status s = ReadId(j, path, &shelf.id); !s) return s;
    const Json* poly = Find(j, "polygon");
    if (poly == nullptr) return Err(path + ".polygon", "missing");
    if (Status s = ReadPoints(*poly, path + ".polygon", &shelf.polygon); !s) return s;
    const Json* height = Find(j, "height");
    if (height == nullptr) return Err(path + ".height", "missing");
    if (Status s = ReadNumber(*height, path + ".height", &shelf.height); !s) return s;
    if (const Json* levels = Find(j, "levels")) {
      if (!levels->is_array()) return Err(path + ".levels", "expected an array of heights");
      for (size_t k = 0; k < levels->size(); ++k) {
        double h = 0.0;
        if (Status s = ReadNumber((*levels)[k], Index(path + ".levels", k), &h); !s) return s;
        shelf.levels.push_back(h);
      }
    }
    site->shelves.push_back(std::move(shelf));
  }
  return Status::Ok();
}

Status ParseAisles(const Json& root, Site* site) {
  const Json* arr = nullptr;
  if (Status s = ArrayOf(root, "aisles", false, &arr); !s || arr == nullptr) return s;
  for (size_t i = 0; i < arr->size(); ++i) {
    const std::string path = Index("aisles", i);
    const Json& j = (*arr)[i];
    if (Status s = RequireObject(j, path); !s) return s;
    Aisle aisle;
    if (Status s = ReadId(j, path, &aisle.id); !s) return s;
    const Json* line = Find(j, "polyline");
    if (line == nullptr) return Err(path + ".polyline", "missing");
    if (Status s = ReadPoints(*line, path + ".polyline", &aisle.polyline); !s) return s;
    const Json* width = Find(j, "width");
    if (width == nullptr) return Err(path + ".width", "missing");
    if (Status s = ReadNumber(*width, path + ".width", &aisle.width); !s) return s;
    site->aisles.push_back(std::move(aisle));
  }
  return Status::Ok();
}

Status ParseZones(const Json& root, Site* site) {
  const Json* arr = nullptr;
  if (Status s = ArrayOf(root, "zones", false, &arr); !s || arr == nullptr) return s;
  for (size_t i = 0; i < arr->size(); ++i) {
    const std::string path = Index("zones", i);
    const Json& j = (*arr)[i];
    if (Status s = RequireObject(j, path); !s) return s;
    Zone zone;
    if (Status s = ReadId(j, path, &zone.id); !s) return s;
    if (const Json* name = Find(j, "name")) {
      if (Status s = ReadString(*name, path + ".name", &zone.name); !s) return s;
    } else {
      zone.name = zone.id;
    }
    const Json* poly = Find(j, "polygon");
    if (poly == nullptr) return Err(path + ".polygon", "missing");
    if (Status s = ReadPoints(*poly, path + ".polygon", &zone.polygon); !s) return s;
    if (const Json* req = Find(j, "requirement")) {
      const std::string rpath = path + ".requirement";
      if (Status s = RequireObject(*req, rpath); !s) return s;
      const Json* cep95 = Find(*req, "cep95");
      if (cep95 == nullptr) return Err(rpath + ".cep95", "missing");
      double v = 0.0;
      if (Status s = ReadNumber(*cep95, rpath + ".cep95", &v); !s) return s;
      if (!(v > 0.0)) return Err(rpath + ".cep95", "expected a positive distance in metres");
      zone.requirement_cep95 = v;
    }
    site->zones.push_back(std::move(zone));
  }
  return Status::Ok();
}

Status ParseTags(const Json& root, Site* site) {
  const Json* arr = nullptr;
  if (Status s = ArrayOf(root, "tags", false, &arr); !s || arr == nullptr) return s;
  for (size_t i = 0; i < arr->size(); ++i) {
    const std::string path = Index("tags", i);
    const Json& j = (*arr)[i];
    if (Status s = RequireObject(j, path); !s) return s;
    TagInfo tag;
    if (Status s = ReadId(j, path, &tag.id); !s) return s;
    if (const Json* kind = Find(j, "kind")) {
      std::string name;
      if (Status s = ReadString(*kind, path + ".kind", &name); !s) return s;
      std::optional<TagKind> k = TagKindFromName(name);
      if (!k) {
        return Err(path + ".kind",
                   "unknown kind " + Quote(name) + " (agv, item, person, reference or unknown)");
      }
      tag.kind = *k;
    }
    if (const Json* height = Find(j, "height")) {
      double h = 0.0;
      if (Status s = ReadNumber(*height, path + ".height", &h); !s) return s;
      tag.height = h;
    }
    if (const Json* pos = Find(j, "pos")) {
      // [x, y] is accepted for a tag at its own height (or the site's tag height).
      if (pos->is_array() && pos->size() == 2) {
        Vec2 xy = Vec2::Zero();
        if (Status s = ReadVec2(*pos, path + ".pos", &xy); !s) return s;
        tag.pos = Vec3(xy.x(), xy.y(), tag.height.value_or(site->tag_height));
      } else {
        Vec3 p = Vec3::Zero();
        if (Status s = ReadVec3(*pos, path + ".pos", &p); !s) return s;
        tag.pos = p;
      }
    }
    site->tags.push_back(std::move(tag));
  }
  return Status::Ok();
}

Status ParseRadio(const Json& root, Site* site) {
  const Json* radio = Find(root, "radio");
  if (radio == nullptr) return Status::Ok();
  if (Status s = RequireObject(*radio, "radio"); !s) return s;
  if (const Json* mode = Find(*radio, "mode")) {
    std::string name;
    if (Status s = ReadString(*mode, "radio.mode", &name); !s) return s;
    if (name == "twr") {
      site->radio.mode = RadioMode::kTwr;
    } else if (name == "tdoa") {
      site->radio.mode = RadioMode::kTdoa;
    } else {
      return Err("radio.mode", "unknown mode " + Quote(name) + " (twr or tdoa)");
    }
  }
  if (const Json* v = Find(*radio, "range_sigma")) {
    if (Status s = ReadNumber(*v, "radio.range_sigma", &site->radio.range_sigma); !s) return s;
  }
  if (const Json* v = Find(*radio, "tdoa_sigma")) {
    if (Status s = ReadNumber(*v, "radio.tdoa_sigma", &site->radio.tdoa_sigma); !s) return s;
  }
  return Status::Ok();
}

// --- Validation helpers ---

bool Finite(const Vec2& v) { return std::isfinite(v.x()) && std::isfinite(v.y()); }
bool Finite(const Vec3& v) { return Finite(Vec2(v.x(), v.y())) && std::isfinite(v.z()); }

double Cross(const Vec2& o, const Vec2& a, const Vec2& b) {
  return (a.x() - o.x()) * (b.y() - o.y()) - (a.y() - o.y()) * (b.x() - o.x());
}

// Proper crossing or touching of segments p1-p2 and q1-q2.
bool Intersect(const Vec2& p1, const Vec2& p2, const Vec2& q1, const Vec2& q2) {
  const double d1 = Cross(q1, q2, p1);
  const double d2 = Cross(q1, q2, p2);
  const double d3 = Cross(p1, p2, q1);
  const double d4 = Cross(p1, p2, q2);
  if (((d1 > 0 && d2 < 0) || (d1 < 0 && d2 > 0)) && ((d3 > 0 && d4 < 0) || (d3 < 0 && d4 > 0))) {
    return true;
  }
  auto on = [](const Vec2& a, const Vec2& b, const Vec2& p, double d) {
    return d == 0.0 && std::min(a.x(), b.x()) <= p.x() && p.x() <= std::max(a.x(), b.x()) &&
           std::min(a.y(), b.y()) <= p.y() && p.y() <= std::max(a.y(), b.y());
  };
  return on(q1, q2, p1, d1) || on(q1, q2, p2, d2) || on(p1, p2, q1, d3) || on(p1, p2, q2, d4);
}

Status ValidatePoints(const std::vector<Vec2>& pts, const std::string& path) {
  for (size_t i = 0; i < pts.size(); ++i) {
    if (!Finite(pts[i])) return Err(Index(path, i), "expected finite numbers");
  }
  return Status::Ok();
}

Status ValidatePolygon(const std::vector<Vec2>& poly, const std::string& path) {
  if (poly.size() < 3) {
    return Err(path, "a polygon needs at least 3 points, got " + std::to_string(poly.size()));
  }
  if (Status s = ValidatePoints(poly, path); !s) return s;
  double area2 = 0.0;
  for (size_t i = 0; i < poly.size(); ++i) {
    const Vec2& a = poly[i];
    const Vec2& b = poly[(i + 1) % poly.size()];
    area2 += a.x() * b.y() - b.x() * a.y();
  }
  if (!(std::abs(area2) > 1e-12)) return Err(path, "the polygon has no area");
  const size_t n = poly.size();
  if (n > kMaxCheckedPolygon) return Status::Ok();
  for (size_t i = 0; i < n; ++i) {
    for (size_t j = i + 1; j < n; ++j) {
      // Adjacent edges share a vertex by construction.
      if (j == i + 1 || (i == 0 && j == n - 1)) continue;
      if (Intersect(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n])) {
        return Err(path, "edges " + std::to_string(i) + " and " + std::to_string(j) +
                             " cross (the polygon must not intersect itself)");
      }
    }
  }
  return Status::Ok();
}

Status CheckId(const std::string& id, const std::string& path, std::set<std::string>* seen) {
  if (!IsValidId(id)) {
    return Err(path, "invalid id " + Quote(id) + " (1-64 characters of [A-Za-z0-9._:-])");
  }
  if (!seen->insert(id).second) return Err(path, "duplicate id " + Quote(id));
  return Status::Ok();
}

}  // namespace

const char* TagKindName(TagKind kind) {
  switch (kind) {
    case TagKind::kAgv:
      return "agv";
    case TagKind::kItem:
      return "item";
    case TagKind::kPerson:
      return "person";
    case TagKind::kReference:
      return "reference";
    case TagKind::kUnknown:
      return "unknown";
  }
  return "unknown";
}

std::optional<TagKind> TagKindFromName(std::string_view name) {
  if (name == "agv") return TagKind::kAgv;
  if (name == "item") return TagKind::kItem;
  if (name == "person") return TagKind::kPerson;
  if (name == "reference") return TagKind::kReference;
  if (name == "unknown") return TagKind::kUnknown;
  return std::nullopt;
}

const char* RadioModeName(RadioMode mode) { return mode == RadioMode::kTdoa ? "tdoa" : "twr"; }

bool IsValidId(std::string_view id) {
  if (id.empty() || id.size() > 64) return false;
  for (char c : id) {
    const bool ok = (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '_' || c == ':' || c == '-';
    if (!ok) return false;
  }
  return true;
}

int Site::AnchorIndex(const std::string& id) const {
  for (size_t i = 0; i < anchors.size(); ++i) {
    if (anchors[i].id == id) return static_cast<int>(i);
  }
  return -1;
}

const TagInfo* Site::FindTag(const std::string& id) const {
  for (const TagInfo& tag : tags) {
    if (tag.id == id) return &tag;
  }
  return nullptr;
}

Status ValidateSite(const Site& site) {
  if (!Finite(site.bounds_min)) return Err("bounds.min", "expected finite numbers");
  if (!Finite(site.bounds_max)) return Err("bounds.max", "expected finite numbers");
  if (!(site.bounds_min.x() < site.bounds_max.x() && site.bounds_min.y() < site.bounds_max.y())) {
    return Err("bounds", "min must be below max in x and y");
  }
  if (!std::isfinite(site.tag_height)) return Err("tag_height", "expected a finite number");
  if (site.anchors.size() < 3) {
    return Err("anchors",
               "at least 3 anchors are needed, got " + std::to_string(site.anchors.size()));
  }
  std::set<std::string> seen;
  for (size_t i = 0; i < site.anchors.size(); ++i) {
    const Anchor& a = site.anchors[i];
    const std::string path = Index("anchors", i);
    if (Status s = CheckId(a.id, path + ".id", &seen); !s) return s;
    if (!Finite(a.pos)) return Err(path + ".pos", "expected 3 finite numbers");
    if (!std::isfinite(a.bias)) return Err(path + ".bias", "expected a finite number");
  }
  seen.clear();
  for (size_t i = 0; i < site.shelves.size(); ++i) {
    const Shelf& sh = site.shelves[i];
    const std::string path = Index("shelves", i);
    if (Status s = CheckId(sh.id, path + ".id", &seen); !s) return s;
    if (Status s = ValidatePolygon(sh.polygon, path + ".polygon"); !s) return s;
    if (!(std::isfinite(sh.height) && sh.height > 0.0)) {
      return Err(path + ".height", "expected a positive finite number");
    }
    // The store keeps an item's level in 16 bits (db/track_chunk.h); no rack has a hundred.
    if (sh.levels.size() > 256) return Err(path + ".levels", "expected at most 256 levels");
    for (size_t k = 0; k < sh.levels.size(); ++k) {
      const double h = sh.levels[k];
      if (!(std::isfinite(h) && h >= 0.0 && h < sh.height)) {
        return Err(Index(path + ".levels", k),
                   "expected a height >= 0 and below the shelf's height");
      }
      if (k > 0 && !(h > sh.levels[k - 1])) {
        return Err(Index(path + ".levels", k), "expected heights in ascending order");
      }
    }
  }
  seen.clear();
  for (size_t i = 0; i < site.aisles.size(); ++i) {
    const Aisle& a = site.aisles[i];
    const std::string path = Index("aisles", i);
    if (Status s = CheckId(a.id, path + ".id", &seen); !s) return s;
    if (a.polyline.size() < 2) {
      return Err(path + ".polyline",
                 "a polyline needs at least 2 points, got " + std::to_string(a.polyline.size()));
    }
    if (Status s = ValidatePoints(a.polyline, path + ".polyline"); !s) return s;
    for (size_t k = 0; k + 1 < a.polyline.size(); ++k) {
      if ((a.polyline[k + 1] - a.polyline[k]).norm() < 1e-9) {
        return Err(Index(path + ".polyline", k + 1), "repeats the previous point");
      }
    }
    if (!(std::isfinite(a.width) && a.width > 0.0)) {
      return Err(path + ".width", "expected a positive finite number");
    }
  }
  seen.clear();
  for (size_t i = 0; i < site.zones.size(); ++i) {
    const Zone& z = site.zones[i];
    const std::string path = Index("zones", i);
    if (Status s = CheckId(z.id, path + ".id", &seen); !s) return s;
    if (Status s = ValidatePolygon(z.polygon, path + ".polygon"); !s) return s;
  }
  seen.clear();
  for (size_t i = 0; i < site.tags.size(); ++i) {
    const TagInfo& t = site.tags[i];
    const std::string path = Index("tags", i);
    if (Status s = CheckId(t.id, path + ".id", &seen); !s) return s;
    if (t.height && !std::isfinite(*t.height)) {
      return Err(path + ".height", "expected a finite number");
    }
    if (t.pos && !Finite(*t.pos)) return Err(path + ".pos", "expected 3 finite numbers");
    if (t.kind == TagKind::kReference && !t.pos) {
      return Err(path + ".pos", "a reference tag needs its surveyed pos");
    }
  }
  if (!(std::isfinite(site.radio.range_sigma) && site.radio.range_sigma > 0.0)) {
    return Err("radio.range_sigma", "expected a positive finite number");
  }
  if (!(std::isfinite(site.radio.tdoa_sigma) && site.radio.tdoa_sigma > 0.0)) {
    return Err("radio.tdoa_sigma", "expected a positive finite number");
  }
  return Status::Ok();
}

Status ParseSite(std::string_view json_text, Site* site) {
  Json root;
  try {
    root = Json::parse(json_text.begin(), json_text.end());
  } catch (const Json::exception& e) {
    // The library's message names the byte offset of the syntax error.
    return Status::Error(std::string("site: invalid JSON: ") + e.what());
  }
  if (!root.is_object()) return Status::Error("site: expected a JSON object at the top level");

  Site out;
  if (const Json* name = Find(root, "name")) {
    if (Status s = ReadString(*name, "name", &out.name); !s) return s;
  }
  const Json* bounds = Find(root, "bounds");
  if (bounds == nullptr) return Err("bounds", "missing");
  if (Status s = RequireObject(*bounds, "bounds"); !s) return s;
  const Json* bmin = Find(*bounds, "min");
  const Json* bmax = Find(*bounds, "max");
  if (bmin == nullptr) return Err("bounds.min", "missing");
  if (bmax == nullptr) return Err("bounds.max", "missing");
  if (Status s = ReadVec2(*bmin, "bounds.min", &out.bounds_min); !s) return s;
  if (Status s = ReadVec2(*bmax, "bounds.max", &out.bounds_max); !s) return s;
  if (const Json* th = Find(root, "tag_height")) {
    if (Status s = ReadNumber(*th, "tag_height", &out.tag_height); !s) return s;
  }
  if (const Json* above = Find(root, "tags_above_anchors")) {
    if (!above->is_boolean()) return Err("tags_above_anchors", "expected true or false");
    out.tags_above_anchors = above->get<bool>();
  }
  if (Status s = ParseAnchors(root, &out); !s) return s;
  if (Status s = ParseShelves(root, &out); !s) return s;
  if (Status s = ParseAisles(root, &out); !s) return s;
  if (Status s = ParseZones(root, &out); !s) return s;
  if (Status s = ParseTags(root, &out); !s) return s;
  if (Status s = ParseRadio(root, &out); !s) return s;
  if (Status s = ValidateSite(out); !s) return s;
  *site = std::move(out);
  return Status::Ok();
}

namespace {

OrderedJson Point(const Vec2& p) { return OrderedJson::array({p.x(), p.y()}); }
OrderedJson Point(const Vec3& p) { return OrderedJson::array({p.x(), p.y(), p.z()}); }
OrderedJson Points(const std::vector<Vec2>& pts) {
  OrderedJson a = OrderedJson::array();
  for (const Vec2& p : pts) a.push_back(Point(p));
  return a;
}

}  // namespace

std::string SiteToJson(const Site& site, int indent) {
  OrderedJson j;
  j["name"] = site.name;
  j["bounds"] = {{"min", Point(site.bounds_min)}, {"max", Point(site.bounds_max)}};
  j["tag_height"] = site.tag_height;
  if (site.tags_above_anchors) j["tags_above_anchors"] = true;
  OrderedJson anchors = OrderedJson::array();
  for (const Anchor& a : site.anchors) {
    OrderedJson o;
    o["id"] = a.id;
    o["pos"] = Point(a.pos);
    if (a.bias != 0.0) o["bias"] = a.bias;
    if (a.surveyed) o["surveyed"] = true;
    anchors.push_back(std::move(o));
  }
  j["anchors"] = std::move(anchors);
  OrderedJson shelves = OrderedJson::array();
  for (const Shelf& s : site.shelves) {
    OrderedJson o;
    o["id"] = s.id;
    o["polygon"] = Points(s.polygon);
    o["height"] = s.height;
    if (!s.levels.empty()) o["levels"] = s.levels;
    shelves.push_back(std::move(o));
  }
  j["shelves"] = std::move(shelves);
  OrderedJson aisles = OrderedJson::array();
  for (const Aisle& a : site.aisles) {
    OrderedJson o;
    o["id"] = a.id;
    o["polyline"] = Points(a.polyline);
    o["width"] = a.width;
    aisles.push_back(std::move(o));
  }
  j["aisles"] = std::move(aisles);
  OrderedJson zones = OrderedJson::array();
  for (const Zone& z : site.zones) {
    OrderedJson o;
    o["id"] = z.id;
    o["name"] = z.name;
    o["polygon"] = Points(z.polygon);
    if (z.requirement_cep95) o["requirement"] = {{"cep95", *z.requirement_cep95}};
    zones.push_back(std::move(o));
  }
  j["zones"] = std::move(zones);
  OrderedJson tags = OrderedJson::array();
  for (const TagInfo& t : site.tags) {
    OrderedJson o;
    o["id"] = t.id;
    o["kind"] = TagKindName(t.kind);
    if (t.height) o["height"] = *t.height;
    if (t.pos) o["pos"] = Point(*t.pos);
    tags.push_back(std::move(o));
  }
  j["tags"] = std::move(tags);
  j["radio"] = {{"mode", RadioModeName(site.radio.mode)},
                {"range_sigma", site.radio.range_sigma},
                {"tdoa_sigma", site.radio.tdoa_sigma}};
  // Ids are validated ASCII, but a site built in code may hold any bytes in a name: replace
  // invalid UTF-8 rather than throw.
  return j.dump(indent, ' ', false, OrderedJson::error_handler_t::replace);
}

}  // namespace rtls::core
