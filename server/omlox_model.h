// The omlox hub API v2 objects we serve (OMLOX.md section 3), as plain data. The encoders and
// decoders are in server/omlox_wire.h, the registry that holds them in server/omlox_hub.h.
// Mapping (OMLOX.md section 4): the site floor is one omlox Zone (its local frame, metres), each
// tag a LocationProvider of type uwb, AGVs, items and people Trackables, our zones Fences.
// Durations are integer milliseconds (-1: infinite), distances metres, times s since the epoch
// (written as RFC 3339 with Z).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "core/types.h"

namespace rtls::server::omlox {

// An object's "properties": any JSON object, kept as its text (preserved as given).
using JsonText = std::string;

struct Zone {
  std::string id;  // UUID
  std::string type = "uwb";
  std::string foreign_id;
  std::string name;
  double floor = 0.0;
  bool incomplete_configuration = true;  // no ground control points: the site is not georeferenced
};

struct Provider {
  std::string id;
  std::string type = "uwb";  // uwb gps wifi rfid ibeacon virtual unknown
  std::string name;
  std::optional<std::int64_t> fence_timeout;  // ms
  std::optional<double> exit_tolerance;       // m
  std::optional<std::int64_t> tolerance_timeout;
  std::optional<std::int64_t> exit_delay;
  JsonText properties;  // "" when none
};

struct Polygon {
  std::vector<core::Vec2> ring;  // open here (first point not repeated); written closed
};

struct Trackable {
  std::string id;                // UUID
  std::string type = "virtual";  // omlox | virtual
  std::string name;
  std::optional<Polygon> geometry;
  std::optional<double> extrusion;
  std::optional<double> radius;
  std::vector<std::string> location_providers;
  std::optional<std::int64_t> fence_timeout;
  std::optional<double> exit_tolerance;
  std::optional<std::int64_t> tolerance_timeout;
  std::optional<std::int64_t> exit_delay;
  JsonText properties;
};

struct Fence {
  std::string id;  // UUID
  // The region: a polygon, or a point with `radius`.
  std::optional<Polygon> polygon;
  std::optional<core::Vec2> point;
  std::optional<double> radius;
  std::optional<double> extrusion;
  std::optional<double> floor;
  std::string crs = "local";
  std::string zone_id;  // the omlox Zone's id (required with crs local)
  std::string foreign_id;
  std::string name;
  std::int64_t timeout = -1;  // ms
  double exit_tolerance = 0.0;
  std::int64_t tolerance_timeout = 0;
  std::int64_t exit_delay = 0;
  JsonText properties;
};

struct Location {
  core::Vec3 position = core::Vec3::Zero();  // local frame, metres
  std::string source;                        // the Zone's id
  std::string provider_type = "uwb";
  std::string provider_id;
  std::vector<std::string> trackables;        // filled in by the hub
  std::optional<double> timestamp_generated;  // s since the epoch
  std::optional<double> timestamp_sent;
  std::string crs = "local";
  std::optional<double> accuracy;  // m
  std::optional<double> floor;
  std::optional<double> speed;
  std::optional<double> course;
  JsonText properties;
};

struct FenceEvent {
  std::string id;  // UUID
  std::string fence_id;
  std::string event_type;    // region_entry | region_exit
  std::string provider_id;   // "" for a trackable's event
  std::string trackable_id;  // "" for a provider's event
  std::vector<std::string> trackables;
  std::string foreign_id;
  std::optional<double> entry_time;
  std::optional<double> exit_time;
};

struct TrackableMotion {
  std::string id;  // the trackable's UUID
  std::string name;
  Location location;
  JsonText properties;  // the trackable's
};

// One of the two objects of a CollisionEvent: a trackable at a position.
struct Collision {
  std::string id;  // trackable UUID
  core::Vec3 position = core::Vec3::Zero();
  std::optional<double> floor;
};

struct CollisionEvent {
  std::string id;              // UUID
  std::string collision_type;  // collision_start | colliding | collision_end
  Collision first;             // the object that triggered the event
  Collision second;
  std::optional<double> start_time;
  std::optional<double> end_time;
  std::optional<double> collision_time;
  double center_distance = 0.0;  // m
};

// An omlox Error body (CONTRACT.md section 8): {"type", "code" (= the HTTP status), "message"}.
struct Error {
  int code = 400;
  std::string message;
};

}  // namespace rtls::server::omlox
