// Every JSON shape of the omlox hub API v2 surface (OMLOX.md sections 3 and 5), written over
// JsonWriter and read with field-named errors. Beside server/wire.h (our own shapes); the tests
// check every answer against docs/api/omlox-hub-2.0.0.json.
// Interop rules kept here (OMLOX.md section 8): durations are JSON integers, times RFC 3339 UTC
// with millisecond precision and "Z", polygon rings closed, ids of zones/trackables/fences UUIDs.
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "server/json_writer.h"
#include "server/omlox_model.h"

namespace rtls::server::omlox {

// "2026-12-19T21:23:50.123Z" for `t` s since the UNIX epoch.
std::string Rfc3339(double t);
// The inverse, for "...Z" or "...+hh:mm" (fractions of any length); nullopt when it is not one.
std::optional<double> ParseRfc3339(std::string_view text);

bool IsUuid(std::string_view s);
// A random (version 4) UUID.
std::string NewUuid();
// A stable UUID for `name` (version 8, from a 128-bit FNV-1a hash): the same tag or zone keeps its
// id across restarts.
std::string NameUuid(std::string_view name);

void WriteZone(JsonWriter& w, const Zone& zone);
void WriteProvider(JsonWriter& w, const Provider& provider);
void WriteTrackable(JsonWriter& w, const Trackable& trackable);
void WriteFence(JsonWriter& w, const Fence& fence);
void WriteLocation(JsonWriter& w, const Location& location);
void WriteFenceEvent(JsonWriter& w, const FenceEvent& event);
void WriteTrackableMotion(JsonWriter& w, const TrackableMotion& motion);
void WriteCollisionEvent(JsonWriter& w, const CollisionEvent& event);

// One object, or a JSON array of them, as a string.
template <typename T, typename Write>
std::string ObjectJson(const T& value, Write write) {
  std::string out;
  JsonWriter w(&out);
  write(w, value);
  return out;
}
template <typename T, typename Write>
std::string ArrayJson(const std::vector<T>& values, Write write) {
  std::string out;
  JsonWriter w(&out);
  w.BeginArray();
  for (const T& v : values) write(w, v);
  w.EndArray();
  return out;
}
std::string IdsJson(const std::vector<std::string>& ids);
// {"type": "bad request", "code": 400, "message": "..."}
std::string ErrorJson(const Error& error);

// Decoders: false with `error` naming the field ("region.coordinates[0]: ...") when the body is
// not the object. A create may leave `id` out (or send the nil UUID): `id` is "" then.
bool ParseProvider(std::string_view body, Provider* out, std::string* error);
bool ParseTrackable(std::string_view body, Trackable* out, std::string* error);
bool ParseFence(std::string_view body, Fence* out, std::string* error);
// One Location, or with `array` a JSON array of them (PUT /providers/locations).
bool ParseLocations(std::string_view body, bool array, std::vector<Location>* out,
                    std::string* error);

// WebSocket (OMLOX.md section 5). Error codes:
enum WsCode : int {
  kUnknownEvent = 10000,
  kUnknownTopic = 10001,
  kSubscriptionFailed = 10002,
  kUnsubscribeFailed = 10003,
  kNotAuthorized = 10004,
  kInvalidPayload = 10005,
};

struct WsRequest {
  std::string event;  // subscribe | unsubscribe | message
  std::string topic;
  std::optional<std::int64_t> subscription_id;
  std::map<std::string, std::string> params;  // numbers and booleans given as their text
  std::string payload;                        // the payload array's JSON text ("" when none)
};
// False (with the WsCode to answer and why) when the text is not a wrapper object.
bool ParseWsRequest(std::string_view text, WsRequest* out, int* code, std::string* error);

std::string WsSubscribedJson(std::string_view topic, std::int64_t subscription_id);
std::string WsUnsubscribedJson(std::string_view topic, std::int64_t subscription_id);
std::string WsErrorJson(int code, std::string_view description);
// {"event": "message", "topic", "subscription_id" (left out when none), "payload": [...]}
// `payload` is the array's JSON text.
std::string WsMessageJson(std::string_view topic, std::optional<std::int64_t> subscription_id,
                          std::string_view payload);

}  // namespace rtls::server::omlox
