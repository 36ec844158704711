#include "server/omlox_wire.h"

#include <array>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>

namespace rtls::server::omlox {
namespace {

using nlohmann::json;

const char* const kProviderTypes[] = {"uwb",     "gps",     "wifi",   "rfid",
                                      "ibeacon", "virtual", "unknown"};

bool IsProviderType(const std::string& s) {
  for (const char* t : kProviderTypes) {
    if (s == t) return true;
  }
  return false;
}

void WritePolygon(JsonWriter& w, const Polygon& p) {
  w.BeginObject().Key("type").String("Polygon").Key("coordinates").BeginArray().BeginArray();
  for (const core::Vec2& v : p.ring) w.BeginArray().Number(v.x()).Number(v.y()).EndArray();
  // Closed ring (OMLOX.md section 8 rule 7): the first position again.
  if (!p.ring.empty())
    w.BeginArray().Number(p.ring.front().x()).Number(p.ring.front().y()).EndArray();
  w.EndArray().EndArray().EndObject();
}

void WriteProperties(JsonWriter& w, const JsonText& properties) {
  if (!properties.empty()) w.Key("properties").Raw(properties);
}

void OptNumber(JsonWriter& w, const char* key, const std::optional<double>& v) {
  if (v) w.Key(key).Number(*v);
}

void OptInt(JsonWriter& w, const char* key, const std::optional<std::int64_t>& v) {
  if (v) w.Key(key).Int(*v);
}

void OptString(JsonWriter& w, const char* key, const std::string& v) {
  if (!v.empty()) w.Key(key).String(v);
}

void OptTime(JsonWriter& w, const char* key, const std::optional<double>& t) {
  if (t) w.Key(key).String(Rfc3339(*t));
}

// --- decoding ---

struct Reader {
  std::string* error;
  bool Fail(const std::string& path, const std::string& why) {
    *error = path + ": " + why;
    return false;
  }
  bool String(const json& o, const char* key, std::string* out, bool required = false) {
    auto it = o.find(key);
    if (it == o.end() || it->is_null()) return required ? Fail(key, "missing") : true;
    if (!it->is_string()) return Fail(key, "expected a string");
    *out = it->get<std::string>();
    return true;
  }
  bool Number(const json& o, const char* key, std::optional<double>* out) {
    auto it = o.find(key);
    if (it == o.end() || it->is_null()) return true;
    if (!it->is_number()) return Fail(key, "expected a number");
    const double v = it->get<double>();
    if (!std::isfinite(v)) return Fail(key, "expected a finite number");
    *out = v;
    return true;
  }
  // Durations in ms: integers (a number with a fraction is refused, as the clients refuse it).
  bool Millis(const json& o, const char* key, std::optional<std::int64_t>* out) {
    auto it = o.find(key);
    if (it == o.end() || it->is_null()) return true;
    if (it->is_number_integer()) {
      *out = it->get<std::int64_t>();
    } else if (it->is_number_float() && std::floor(it->get<double>()) == it->get<double>() &&
               std::fabs(it->get<double>()) < 9e15) {
      *out = static_cast<std::int64_t>(it->get<double>());
    } else {
      return Fail(key, "expected an integer number of milliseconds");
    }
    if (*out < -1) return Fail(key, "expected -1 (infinite) or a duration >= 0 ms");
    return true;
  }
  bool Properties(const json& o, JsonText* out) {
    auto it = o.find("properties");
    if (it == o.end() || it->is_null()) return true;
    if (!it->is_object()) return Fail("properties", "expected an object");
    *out = it->dump();
    return true;
  }
  bool Id(const json& o, std::string* out) {
    std::string id;
    if (!String(o, "id", &id)) return false;
    if (id.empty() || id == "00000000-0000-0000-0000-000000000000") return true;  // generate one
    if (!IsUuid(id)) return Fail("id", "expected a UUID");
    *out = id;
    return true;
  }
  bool Positions(const json& ring, const std::string& path, std::vector<core::Vec2>* out) {
    if (!ring.is_array()) return Fail(path, "expected an array of positions");
    for (std::size_t i = 0; i < ring.size(); ++i) {
      const json& p = ring[i];
      const std::string at = path + "[" + std::to_string(i) + "]";
      if (!p.is_array() || p.size() < 2 || p.size() > 3)
        return Fail(at, "expected [x, y] or [x, y, z]");
      for (const json& c : p) {
        if (!c.is_number() || !std::isfinite(c.get<double>())) return Fail(at, "expected numbers");
      }
      out->emplace_back(p[0].get<double>(), p[1].get<double>());
    }
    return true;
  }
  bool PolygonOf(const json& g, const std::string& path, Polygon* out) {
    if (!g.is_object()) return Fail(path, "expected a GeoJSON Polygon");
    auto coords = g.find("coordinates");
    if (coords == g.end() || !coords->is_array() || coords->empty()) {
      return Fail(path + ".coordinates", "expected an array of linear rings");
    }
    std::vector<core::Vec2> ring;
    if (!Positions((*coords)[0], path + ".coordinates[0]", &ring)) return false;
    if (ring.size() < 4 || ring.front() != ring.back()) {
      return Fail(path + ".coordinates[0]",
                  "expected a closed ring (>= 4 positions, the last equal to the first)");
    }
    ring.pop_back();
    out->ring = std::move(ring);
    return true;
  }
};

bool ParseObject(std::string_view body, json* out, std::string* error) {
  *out = json::parse(body.begin(), body.end(), nullptr, false);
  if (out->is_discarded()) {
    *error = "body: not JSON";
    return false;
  }
  if (!out->is_object()) {
    *error = "body: expected a JSON object";
    return false;
  }
  return true;
}

bool LocationOf(const json& o, Reader& r, Location* loc) {
  if (!o.is_object()) return r.Fail("location", "expected an object");
  auto pos = o.find("position");
  if (pos == o.end() || !pos->is_object()) return r.Fail("position", "expected a GeoJSON Point");
  auto coords = pos->find("coordinates");
  if (pos->value("type", "") != "Point" || coords == pos->end() || !coords->is_array() ||
      coords->size() < 2 || coords->size() > 3) {
    return r.Fail("position", "expected a GeoJSON Point with 2 or 3 coordinates");
  }
  for (const json& c : *coords) {
    if (!c.is_number() || !std::isfinite(c.get<double>())) {
      return r.Fail("position.coordinates", "expected finite numbers");
    }
  }
  loc->position = core::Vec3((*coords)[0].get<double>(), (*coords)[1].get<double>(),
                             coords->size() > 2 ? (*coords)[2].get<double>() : 0.0);
  if (!r.String(o, "source", &loc->source, true)) return false;
  if (!r.String(o, "provider_type", &loc->provider_type, true)) return false;
  if (!IsProviderType(loc->provider_type)) {
    return r.Fail("provider_type", "expected uwb, gps, wifi, rfid, ibeacon, virtual or unknown");
  }
  if (!r.String(o, "provider_id", &loc->provider_id, true)) return false;
  if (loc->provider_id.empty()) return r.Fail("provider_id", "expected a non-empty id");
  if (!r.String(o, "crs", &loc->crs)) return false;
  if (loc->crs.empty()) loc->crs = "local";
  for (const char* key : {"timestamp_generated", "timestamp_sent"}) {
    std::string text;
    if (!r.String(o, key, &text)) return false;
    if (text.empty()) continue;
    const std::optional<double> t = ParseRfc3339(text);
    if (!t) return r.Fail(key, "expected an RFC 3339 time with a zone (\"...Z\")");
    (std::string_view(key) == "timestamp_generated" ? loc->timestamp_generated
                                                    : loc->timestamp_sent) = t;
  }
  return r.Number(o, "accuracy", &loc->accuracy) && r.Number(o, "floor", &loc->floor) &&
         r.Number(o, "speed", &loc->speed) && r.Number(o, "course", &loc->course) &&
         r.Properties(o, &loc->properties);
}

}  // namespace

std::string Rfc3339(double t) {
  if (!std::isfinite(t)) t = 0.0;
  double whole = std::floor(t);
  long long ms = std::llround((t - whole) * 1000.0);
  if (ms >= 1000) {
    whole += 1.0;
    ms -= 1000;
  }
  const std::time_t secs = static_cast<std::time_t>(whole);
  std::tm tm{};
  gmtime_r(&secs, &tm);
  char buf[64];
  std::snprintf(buf, sizeof buf, "%04d-%02d-%02dT%02d:%02d:%02d.%03dZ", tm.tm_year + 1900,
                tm.tm_mon + 1, tm.tm_mday, tm.tm_hour, tm.tm_min, tm.tm_sec, static_cast<int>(ms));
  return buf;
}

std::optional<double> ParseRfc3339(std::string_view s) {
  int y = 0, mo = 0, d = 0, h = 0, mi = 0, sec = 0;
  if (s.size() < 20) return std::nullopt;
  const std::string text(s);
  int consumed = 0;
  if (std::sscanf(text.c_str(), "%4d-%2d-%2d%*1[Tt ]%2d:%2d:%2d%n", &y, &mo, &d, &h, &mi, &sec,
                  &consumed) != 6 ||
      consumed != 19) {
    return std::nullopt;
  }
  if (mo < 1 || mo > 12 || d < 1 || d > 31 || h > 23 || mi > 59 || sec > 60) return std::nullopt;
  std::size_t i = 19;
  double frac = 0.0;
  if (i < s.size() && s[i] == '.') {
    double scale = 0.1;
    ++i;
    const std::size_t start = i;
    while (i < s.size() && s[i] >= '0' && s[i] <= '9') {
      frac += (s[i] - '0') * scale;
      scale /= 10.0;
      ++i;
    }
    if (i == start) return std::nullopt;
  }
  int offset_s = 0;
  if (i < s.size() && (s[i] == 'Z' || s[i] == 'z')) {
    ++i;
  } else if (i + 6 == s.size() && (s[i] == '+' || s[i] == '-') && s[i + 3] == ':') {
    int oh = 0, om = 0;
    if (std::sscanf(text.c_str() + i + 1, "%2d:%2d", &oh, &om) != 2 || oh > 23 || om > 59) {
      return std::nullopt;
    }
    offset_s = (s[i] == '+' ? 1 : -1) * (oh * 3600 + om * 60);
    i += 6;
  } else {
    return std::nullopt;
  }
  if (i != s.size()) return std::nullopt;
  std::tm tm{};
  tm.tm_year = y - 1900;
  tm.tm_mon = mo - 1;
  tm.tm_mday = d;
  tm.tm_hour = h;
  tm.tm_min = mi;
  tm.tm_sec = sec;
  const std::time_t t = timegm(&tm);
  return static_cast<double>(t) - offset_s + frac;
}

bool IsUuid(std::string_view s) {
  if (s.size() != 36) return false;
  for (std::size_t i = 0; i < s.size(); ++i) {
    const char c = s[i];
    if (i == 8 || i == 13 || i == 18 || i == 23) {
      if (c != '-') return false;
    } else if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f') || (c >= 'A' && c <= 'F'))) {
      return false;
    }
  }
  return true;
}

namespace {

std::string FormatUuid(std::array<std::uint8_t, 16> b, int version) {
  b[6] = static_cast<std::uint8_t>((b[6] & 0x0f) | (version << 4));
  b[8] = static_cast<std::uint8_t>((b[8] & 0x3f) | 0x80);  // RFC 9562 variant
  char out[37];
  std::snprintf(out, sizeof out,
                "%02x%02x%02x%02x-%02x%02x-%02x%02x-%02x%02x-%02x%02x%02x%02x%02x%02x", b[0], b[1],
                b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9], b[10], b[11], b[12], b[13], b[14],
                b[15]);
  return out;
}

}  // namespace

std::string NewUuid() {
  static std::mutex mu;
  static std::mt19937_64 rng{std::random_device{}()};
  std::array<std::uint8_t, 16> b{};
  {
    std::lock_guard<std::mutex> lock(mu);
    for (int i = 0; i < 2; ++i) {
      const std::uint64_t v = rng();
      for (int k = 0; k < 8; ++k)
        b[static_cast<std::size_t>(i * 8 + k)] = static_cast<std::uint8_t>(v >> (8 * k));
    }
  }
  return FormatUuid(b, 4);
}

std::string NameUuid(std::string_view name) {
  // Two 64-bit FNV-1a hashes with different offsets: 128 stable bits.
  std::uint64_t h1 = 0xcbf29ce484222325ULL;
  std::uint64_t h2 = 0x84222325cbf29ce4ULL;
  for (const char c : name) {
    h1 = (h1 ^ static_cast<unsigned char>(c)) * 0x100000001b3ULL;
    h2 = (h2 ^ static_cast<unsigned char>(c)) * 0x100000001b3ULL;
    h2 ^= h2 >> 29;
  }
  std::array<std::uint8_t, 16> b{};
  for (int k = 0; k < 8; ++k) {
    b[static_cast<std::size_t>(k)] = static_cast<std::uint8_t>(h1 >> (8 * k));
    b[static_cast<std::size_t>(8 + k)] = static_cast<std::uint8_t>(h2 >> (8 * k));
  }
  return FormatUuid(b, 8);
}

void WriteZone(JsonWriter& w, const Zone& z) {
  w.BeginObject().Key("id").String(z.id).Key("type").String(z.type);
  OptString(w, "foreign_id", z.foreign_id);
  OptString(w, "name", z.name);
  w.Key("floor").Number(z.floor);
  w.Key("incomplete_configuration").Bool(z.incomplete_configuration);
  w.EndObject();
}

void WriteProvider(JsonWriter& w, const Provider& p) {
  w.BeginObject().Key("id").String(p.id).Key("type").String(p.type);
  OptString(w, "name", p.name);
  OptInt(w, "fence_timeout", p.fence_timeout);
  OptNumber(w, "exit_tolerance", p.exit_tolerance);
  OptInt(w, "tolerance_timeout", p.tolerance_timeout);
  OptInt(w, "exit_delay", p.exit_delay);
  WriteProperties(w, p.properties);
  w.EndObject();
}

void WriteTrackable(JsonWriter& w, const Trackable& t) {
  w.BeginObject().Key("id").String(t.id).Key("type").String(t.type);
  OptString(w, "name", t.name);
  if (t.geometry) {
    w.Key("geometry");
    WritePolygon(w, *t.geometry);
  }
  OptNumber(w, "extrusion", t.extrusion);
  OptNumber(w, "radius", t.radius);
  w.Key("location_providers").BeginArray();
  for (const std::string& p : t.location_providers) w.String(p);
  w.EndArray();
  OptInt(w, "fence_timeout", t.fence_timeout);
  OptNumber(w, "exit_tolerance", t.exit_tolerance);
  OptInt(w, "tolerance_timeout", t.tolerance_timeout);
  OptInt(w, "exit_delay", t.exit_delay);
  WriteProperties(w, t.properties);
  w.EndObject();
}

void WriteFence(JsonWriter& w, const Fence& f) {
  w.BeginObject().Key("id").String(f.id).Key("region");
  if (f.polygon) {
    WritePolygon(w, *f.polygon);
  } else {
    const core::Vec2 p = f.point.value_or(core::Vec2::Zero());
    w.BeginObject().Key("type").String("Point").Key("coordinates").BeginArray();
    w.Number(p.x()).Number(p.y()).EndArray().EndObject();
  }
  OptNumber(w, "radius", f.radius);
  OptNumber(w, "extrusion", f.extrusion);
  OptNumber(w, "floor", f.floor);
  w.Key("crs").String(f.crs);
  OptString(w, "zone_id", f.zone_id);
  OptString(w, "foreign_id", f.foreign_id);
  OptString(w, "name", f.name);
  w.Key("timeout").Int(f.timeout);
  w.Key("exit_tolerance").Number(f.exit_tolerance);
  w.Key("tolerance_timeout").Int(f.tolerance_timeout);
  w.Key("exit_delay").Int(f.exit_delay);
  w.Key("elevation_ref").String("floor");
  WriteProperties(w, f.properties);
  w.EndObject();
}

void WriteLocation(JsonWriter& w, const Location& l) {
  w.BeginObject().Key("position").BeginObject().Key("type").String("Point");
  w.Key("coordinates").BeginArray().Number(l.position.x()).Number(l.position.y());
  w.Number(l.position.z()).EndArray().EndObject();
  w.Key("source").String(l.source).Key("provider_type").String(l.provider_type);
  w.Key("provider_id").String(l.provider_id);
  w.Key("trackables").BeginArray();
  for (const std::string& t : l.trackables) w.String(t);
  w.EndArray();
  OptTime(w, "timestamp_generated", l.timestamp_generated);
  OptTime(w, "timestamp_sent", l.timestamp_sent);
  w.Key("crs").String(l.crs);
  OptNumber(w, "accuracy", l.accuracy);
  OptNumber(w, "floor", l.floor);
  OptNumber(w, "speed", l.speed);
  OptNumber(w, "course", l.course);
  w.Key("elevation_ref").String("floor");
  WriteProperties(w, l.properties);
  w.EndObject();
}

void WriteFenceEvent(JsonWriter& w, const FenceEvent& e) {
  w.BeginObject().Key("id").String(e.id).Key("fence_id").String(e.fence_id);
  w.Key("event_type").String(e.event_type);
  if (!e.provider_id.empty()) w.Key("provider_id").String(e.provider_id);
  if (!e.trackable_id.empty()) w.Key("trackable_id").String(e.trackable_id);
  w.Key("trackables").BeginArray();
  for (const std::string& t : e.trackables) w.String(t);
  w.EndArray();
  OptString(w, "foreign_id", e.foreign_id);
  OptTime(w, "entry_time", e.entry_time);
  OptTime(w, "exit_time", e.exit_time);
  w.EndObject();
}

void WriteTrackableMotion(JsonWriter& w, const TrackableMotion& m) {
  w.BeginObject().Key("id").String(m.id);
  OptString(w, "name", m.name);
  w.Key("location");
  WriteLocation(w, m.location);
  WriteProperties(w, m.properties);
  w.EndObject();
}

void WriteCollisionEvent(JsonWriter& w, const CollisionEvent& e) {
  w.BeginObject().Key("id").String(e.id).Key("collision_type").String(e.collision_type);
  w.Key("collisions").BeginArray();
  for (const Collision* c : {&e.first, &e.second}) {
    w.BeginObject().Key("id").String(c->id).Key("object_type").String("trackable");
    w.Key("position").BeginObject().Key("type").String("Point");
    w.Key("coordinates").BeginArray().Number(c->position.x()).Number(c->position.y());
    w.Number(c->position.z()).EndArray().EndObject();
    OptNumber(w, "floor", c->floor);
    w.EndObject();
  }
  w.EndArray();
  OptTime(w, "start_time", e.start_time);
  OptTime(w, "end_time", e.end_time);
  OptTime(w, "collision_time", e.collision_time);
  w.Key("center_distance").Number(e.center_distance);
  w.EndObject();
}

std::string IdsJson(const std::vector<std::string>& ids) {
  std::string out;
  JsonWriter w(&out);
  w.BeginArray();
  for (const std::string& id : ids) w.String(id);
  w.EndArray();
  return out;
}

std::string ErrorJson(const Error& e) {
  const char* type = "error";
  switch (e.code) {
    case 400:
      type = "bad request";
      break;
    case 401:
      type = "unauthorized";
      break;
    case 403:
      type = "forbidden";
      break;
    case 404:
      type = "not found";
      break;
    case 409:
      type = "conflict";
      break;
    case 413:
      type = "payload too large";
      break;
    case 503:
      type = "service unavailable";
      break;
    default:
      type = e.code >= 500 ? "internal server error" : "bad request";
      break;
  }
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("type").String(type).Key("code").Int(e.code);
  if (!e.message.empty()) w.Key("message").String(e.message);
  w.EndObject();
  return out;
}

bool ParseProvider(std::string_view body, Provider* out, std::string* error) {
  json o;
  if (!ParseObject(body, &o, error)) return false;
  Reader r{error};
  Provider p;
  if (!r.String(o, "id", &p.id, true)) return false;
  if (p.id.empty() || p.id.size() > 64) return r.Fail("id", "expected an id of 1-64 characters");
  if (!r.String(o, "type", &p.type, true)) return false;
  if (!IsProviderType(p.type))
    return r.Fail("type", "expected uwb, gps, wifi, rfid, ibeacon, virtual or unknown");
  std::optional<double> tolerance;
  if (!r.String(o, "name", &p.name) || !r.Millis(o, "fence_timeout", &p.fence_timeout) ||
      !r.Number(o, "exit_tolerance", &p.exit_tolerance) ||
      !r.Millis(o, "tolerance_timeout", &p.tolerance_timeout) ||
      !r.Millis(o, "exit_delay", &p.exit_delay) || !r.Properties(o, &p.properties)) {
    return false;
  }
  *out = std::move(p);
  return true;
}

bool ParseTrackable(std::string_view body, Trackable* out, std::string* error) {
  json o;
  if (!ParseObject(body, &o, error)) return false;
  Reader r{error};
  Trackable t;
  if (!r.Id(o, &t.id)) return false;
  if (!r.String(o, "type", &t.type, true)) return false;
  if (t.type != "omlox" && t.type != "virtual") return r.Fail("type", "expected omlox or virtual");
  if (!r.String(o, "name", &t.name)) return false;
  if (auto g = o.find("geometry"); g != o.end() && !g->is_null()) {
    Polygon poly;
    if (!r.PolygonOf(*g, "geometry", &poly)) return false;
    t.geometry = std::move(poly);
  }
  if (auto lp = o.find("location_providers"); lp != o.end() && !lp->is_null()) {
    if (!lp->is_array()) return r.Fail("location_providers", "expected an array of provider ids");
    for (std::size_t i = 0; i < lp->size(); ++i) {
      if (!(*lp)[i].is_string()) {
        return r.Fail("location_providers[" + std::to_string(i) + "]", "expected a provider id");
      }
      t.location_providers.push_back((*lp)[i].get<std::string>());
    }
  }
  if (!r.Number(o, "extrusion", &t.extrusion) || !r.Number(o, "radius", &t.radius) ||
      !r.Millis(o, "fence_timeout", &t.fence_timeout) ||
      !r.Number(o, "exit_tolerance", &t.exit_tolerance) ||
      !r.Millis(o, "tolerance_timeout", &t.tolerance_timeout) ||
      !r.Millis(o, "exit_delay", &t.exit_delay) || !r.Properties(o, &t.properties)) {
    return false;
  }
  *out = std::move(t);
  return true;
}

bool ParseFence(std::string_view body, Fence* out, std::string* error) {
  json o;
  if (!ParseObject(body, &o, error)) return false;
  Reader r{error};
  Fence f;
  if (!r.Id(o, &f.id)) return false;
  auto region = o.find("region");
  if (region == o.end() || !region->is_object())
    return r.Fail("region", "expected a GeoJSON Point or Polygon");
  const std::string type = region->value("type", "");
  if (type == "Polygon") {
    Polygon poly;
    if (!r.PolygonOf(*region, "region", &poly)) return false;
    f.polygon = std::move(poly);
  } else if (type == "Point") {
    std::vector<core::Vec2> p;
    auto c = region->find("coordinates");
    if (c == region->end() || !r.Positions(json::array({*c}), "region.coordinates", &p)) {
      return r.Fail("region.coordinates", "expected [x, y]");
    }
    f.point = p.front();
  } else {
    return r.Fail("region.type", "expected Point or Polygon");
  }
  if (!r.Number(o, "radius", &f.radius) || !r.Number(o, "extrusion", &f.extrusion) ||
      !r.Number(o, "floor", &f.floor)) {
    return false;
  }
  if (f.point && !(f.radius && *f.radius > 0))
    return r.Fail("radius", "a Point region needs a radius > 0 m");
  if (!r.String(o, "crs", &f.crs)) return false;
  if (f.crs.empty()) f.crs = "EPSG:4326";  // omlox: a fence without crs is in WGS84
  if (f.crs != "local")
    return r.Fail("crs", "only \"local\" (with zone_id) is served here; no georeference");
  if (!r.String(o, "zone_id", &f.zone_id, true)) return false;
  std::optional<std::int64_t> timeout, tolerance_timeout, exit_delay;
  std::optional<double> exit_tolerance;
  if (!r.String(o, "foreign_id", &f.foreign_id) || !r.String(o, "name", &f.name) ||
      !r.Millis(o, "timeout", &timeout) || !r.Number(o, "exit_tolerance", &exit_tolerance) ||
      !r.Millis(o, "tolerance_timeout", &tolerance_timeout) ||
      !r.Millis(o, "exit_delay", &exit_delay) || !r.Properties(o, &f.properties)) {
    return false;
  }
  f.timeout = timeout.value_or(-1);
  f.exit_tolerance = exit_tolerance.value_or(0.0);
  f.tolerance_timeout = tolerance_timeout.value_or(0);
  f.exit_delay = exit_delay.value_or(0);
  *out = std::move(f);
  return true;
}

bool ParseLocations(std::string_view body, bool array, std::vector<Location>* out,
                    std::string* error) {
  const json doc = json::parse(body.begin(), body.end(), nullptr, false);
  if (doc.is_discarded()) {
    *error = "body: not JSON";
    return false;
  }
  Reader r{error};
  if (!array) {
    Location loc;
    if (!LocationOf(doc, r, &loc)) return false;
    out->push_back(std::move(loc));
    return true;
  }
  if (!doc.is_array()) return r.Fail("body", "expected an array of Location objects");
  for (std::size_t i = 0; i < doc.size(); ++i) {
    Location loc;
    if (!LocationOf(doc[i], r, &loc)) {
      *error = "[" + std::to_string(i) + "]." + *error;
      return false;
    }
    out->push_back(std::move(loc));
  }
  return true;
}

bool ParseWsRequest(std::string_view text, WsRequest* out, int* code, std::string* error) {
  const json o = json::parse(text.begin(), text.end(), nullptr, false);
  if (o.is_discarded() || !o.is_object()) {
    *code = kUnknownEvent;
    *error = "message: expected a JSON object with \"event\"";
    return false;
  }
  auto event = o.find("event");
  if (event == o.end() || !event->is_string()) {
    *code = kUnknownEvent;
    *error = "event: missing";
    return false;
  }
  out->event = event->get<std::string>();
  if (auto topic = o.find("topic"); topic != o.end() && topic->is_string())
    out->topic = topic->get<std::string>();
  if (auto sid = o.find("subscription_id"); sid != o.end() && !sid->is_null()) {
    if (!sid->is_number_integer()) {
      *code = out->event == "unsubscribe" ? kUnsubscribeFailed : kUnknownEvent;
      *error = "subscription_id: expected an integer";
      return false;
    }
    out->subscription_id = sid->get<std::int64_t>();
  }
  if (auto params = o.find("params"); params != o.end() && !params->is_null()) {
    if (!params->is_object()) {
      *code = kSubscriptionFailed;
      *error = "params: expected an object";
      return false;
    }
    for (const auto& [key, value] : params->items()) {
      // Clients send every value as a string (OMLOX.md section 8 rule 9); numbers are taken too.
      out->params[key] = value.is_string() ? value.get<std::string>() : value.dump();
    }
  }
  if (auto payload = o.find("payload"); payload != o.end() && !payload->is_null()) {
    if (!payload->is_array()) {
      *code = kInvalidPayload;
      *error = "payload: expected an array";
      return false;
    }
    out->payload = payload->dump();
  }
  return true;
}

std::string WsSubscribedJson(std::string_view topic, std::int64_t subscription_id) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("event").String("subscribed").Key("topic").String(topic);
  w.Key("subscription_id").Int(subscription_id).EndObject();
  return out;
}

std::string WsUnsubscribedJson(std::string_view topic, std::int64_t subscription_id) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("event").String("unsubscribed");
  if (!topic.empty()) w.Key("topic").String(topic);
  w.Key("subscription_id").Int(subscription_id).EndObject();
  return out;
}

std::string WsErrorJson(int code, std::string_view description) {
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("event").String("error").Key("code").Int(code);
  w.Key("description").String(description).EndObject();
  return out;
}

std::string WsMessageJson(std::string_view topic, std::optional<std::int64_t> subscription_id,
                          std::string_view payload) {
  std::string out;
  out.reserve(64 + payload.size());
  JsonWriter w(&out);
  w.BeginObject().Key("event").String("message").Key("topic").String(topic);
  if (subscription_id) w.Key("subscription_id").Int(*subscription_id);
  w.Key("payload").Raw(payload.empty() ? std::string_view("[]") : payload).EndObject();
  return out;
}

}  // namespace rtls::server::omlox
