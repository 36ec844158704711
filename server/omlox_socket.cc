#include "server/omlox_socket.h"

#include <cmath>
#include <cstdlib>
#include <unordered_map>
#include <utility>

#include "server/json_writer.h"
#include "server/omlox_hub.h"
#include "server/omlox_wire.h"

namespace rtls::server::omlox {
namespace {

constexpr const char* kTopicNames[kTopics] = {"location_updates", "fence_events",
                                              "trackable_motions", "collision_events"};

// The filter keys each topic honours (OMLOX.md section 5); others are ignored.
bool Honours(Topic topic, const std::string& key) {
  static const std::vector<std::string> kKeys[kTopics] = {
      {"provider_id", "provider_type", "source", "accuracy", "floor"},
      {"fence_id", "foreign_id", "provider_id", "trackable_id", "event_type", "object_type"},
      {"id", "provider_id", "accuracy", "floor"},
      {"object_id_1", "object_id_2", "collision_type", "floor"}};
  for (const std::string& k : kKeys[static_cast<std::size_t>(topic)]) {
    if (k == key) return true;
  }
  return false;
}

std::vector<std::string> SplitList(const std::string& value) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (start <= value.size()) {
    const std::size_t comma = value.find(',', start);
    const std::size_t end = comma == std::string::npos ? value.size() : comma;
    std::string part = value.substr(start, end - start);
    if (!part.empty()) out.push_back(std::move(part));
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  return out;
}

bool AnyOf(const std::vector<std::string>& values, const std::string& v) {
  for (const std::string& x : values) {
    if (x == v) return true;
  }
  return false;
}

void Finish(std::vector<Outbound::Item>& items, std::string* all) {
  if (items.empty()) return;
  all->push_back('[');
  for (std::size_t i = 0; i < items.size(); ++i) {
    if (i > 0) all->push_back(',');
    all->append(items[i].json);
  }
  all->push_back(']');
}

template <typename T, typename Write>
std::string Encode(const T& value, Write write) {
  std::string out;
  JsonWriter w(&out);
  write(w, value);
  return out;
}

}  // namespace

const char* TopicName(Topic topic) { return kTopicNames[static_cast<std::size_t>(topic)]; }

std::optional<Topic> TopicFromName(std::string_view name) {
  for (std::size_t i = 0; i < kTopics; ++i) {
    if (name == kTopicNames[i]) return static_cast<Topic>(i);
  }
  return std::nullopt;
}

bool Outbound::empty() const {
  for (const auto& v : items) {
    if (!v.empty()) return false;
  }
  return true;
}

std::shared_ptr<const Outbound> BuildOutbound(const Hub& hub, const std::vector<core::Fix>& fixes,
                                              const std::vector<core::ZoneEvent>& events,
                                              const std::vector<FenceEvent>& created_fence_events,
                                              const std::vector<core::ProximityEvent>& proximity) {
  auto out = std::make_shared<Outbound>();
  // Provider -> its trackables, read once for the batch.
  const std::vector<Trackable> trackables = hub.Trackables();
  std::unordered_map<std::string, std::vector<const Trackable*>> of_provider;
  for (const Trackable& t : trackables) {
    for (const std::string& p : t.location_providers) of_provider[p].push_back(&t);
  }
  auto trackables_of = [&](const std::string& tag) {
    std::vector<std::string> ids;
    auto it = of_provider.find(tag);
    if (it != of_provider.end()) {
      for (const Trackable* t : it->second) ids.push_back(t->id);
    }
    return ids;
  };
  auto& locations = out->items[static_cast<std::size_t>(Topic::kLocationUpdates)];
  auto& motions = out->items[static_cast<std::size_t>(Topic::kTrackableMotions)];
  locations.reserve(fixes.size());
  for (const core::Fix& fix : fixes) {
    const Location l = hub.LocationOfFix(fix, trackables_of(fix.tag));
    Outbound::Item item;
    item.json = Encode(l, WriteLocation);
    item.provider_id = l.provider_id;
    item.provider_type = l.provider_type;
    item.source = l.source;
    item.accuracy = l.accuracy;
    item.floor = l.floor;
    auto it = of_provider.find(fix.tag);
    if (it != of_provider.end()) {
      for (const Trackable* t : it->second) {
        TrackableMotion m;
        m.id = t->id;
        m.name = t->name;
        m.location = l;
        m.properties = t->properties;
        Outbound::Item motion = item;
        motion.json = Encode(m, WriteTrackableMotion);
        motion.id = t->id;
        motions.push_back(std::move(motion));
      }
    }
    locations.push_back(std::move(item));
  }
  auto& fence_events = out->items[static_cast<std::size_t>(Topic::kFenceEvents)];
  // A fence event as the socket sends it, with what its subscriptions filter on.
  const auto fence_item = [&hub](const FenceEvent& f) {
    Outbound::Item item;
    item.json = Encode(f, WriteFenceEvent);
    item.id = f.fence_id;
    item.foreign_id = f.foreign_id;
    item.provider_id = f.provider_id;
    item.trackables = f.trackables;
    item.event_type = f.event_type;
    item.object_type = "location_provider";
    item.floor = hub.zone().floor;
    return item;
  };
  for (const core::ZoneEvent& e : events) {
    const std::optional<Fence> fence = hub.FenceOfZone(e.zone);
    if (!fence) continue;
    FenceEvent f;
    f.id = NewUuid();
    f.fence_id = fence->id;
    f.event_type = e.enter ? "region_entry" : "region_exit";
    f.provider_id = e.tag;
    f.trackables = trackables_of(e.tag);
    f.foreign_id = fence->foreign_id;
    if (e.enter) {
      f.entry_time = e.t;
    } else {
      f.exit_time = e.t;
    }
    fence_events.push_back(fence_item(f));
  }
  for (const FenceEvent& f : created_fence_events) fence_events.push_back(fence_item(f));
  auto& collisions = out->items[static_cast<std::size_t>(Topic::kCollisionEvents)];
  for (const core::ProximityEvent& p : proximity) {
    const std::vector<std::string> agv = trackables_of(p.agv);
    const std::vector<std::string> person = trackables_of(p.person);
    if (agv.empty() || person.empty()) continue;  // collisions are between trackables
    CollisionEvent c;
    c.id = NewUuid();
    c.collision_type = p.phase == core::ProximityPhase::kStart     ? "collision_start"
                       : p.phase == core::ProximityPhase::kOngoing ? "colliding"
                                                                   : "collision_end";
    Collision a{agv.front(), core::Vec3(p.agv_pos.x(), p.agv_pos.y(), 0.0), hub.zone().floor};
    Collision b{person.front(), core::Vec3(p.person_pos.x(), p.person_pos.y(), 0.0),
                hub.zone().floor};
    c.first = p.person_triggered ? b : a;
    c.second = p.person_triggered ? a : b;
    c.start_time = p.start_time;
    if (p.phase == core::ProximityPhase::kEnd) c.end_time = p.t;
    c.collision_time = p.t;
    c.center_distance = p.distance;
    Outbound::Item item;
    item.json = Encode(c, WriteCollisionEvent);
    item.event_type = c.collision_type;
    item.object_id_1 = c.first.id;
    item.object_id_2 = c.second.id;
    item.floor = hub.zone().floor;
    collisions.push_back(std::move(item));
  }
  for (std::size_t i = 0; i < kTopics; ++i) Finish(out->items[i], &out->all[i]);
  return out;
}

Socket::Socket(SocketOptions options, Publish publish)
    : options_(std::move(options)), publish_(std::move(publish)) {}

std::string Socket::Subscribe(const std::string& topic,
                              const std::map<std::string, std::string>& params) {
  const std::optional<Topic> t = TopicFromName(topic);
  if (!t) {
    if (topic == "proximity_updates" || topic == "location_updates:geojson" ||
        topic == "fence_events:geojson") {
      return WsErrorJson(kSubscriptionFailed, "topic: " + topic + " is not served here yet");
    }
    return WsErrorJson(kUnknownTopic, "topic: unknown topic '" + topic + "'");
  }
  if (subscriptions_.size() >= options_.max_subscriptions) {
    return WsErrorJson(kSubscriptionFailed, "subscribe: more than " +
                                                std::to_string(options_.max_subscriptions) +
                                                " subscriptions on one connection");
  }
  Subscription s;
  s.id = next_id_++;
  s.topic = *t;
  for (const auto& [key, value] : params) {
    if (key == "crs") {
      if (value != "local") {
        return WsErrorJson(kSubscriptionFailed,
                           "params.crs: only \"local\" is served (no projection yet)");
      }
      continue;
    }
    if (key == "zone_id") {
      if (value != options_.zone_id) {
        return WsErrorJson(kSubscriptionFailed, "params.zone_id: not this hub's zone");
      }
      continue;
    }
    if (!Honours(*t, key)) continue;  // token, geojson and other keys
    Filter f;
    f.key = key;
    if (key == "accuracy" || key == "floor") {
      char* end = nullptr;
      const double v = std::strtod(value.c_str(), &end);
      if (value.empty() || end != value.c_str() + value.size() || !std::isfinite(v)) {
        return WsErrorJson(kSubscriptionFailed, "params." + key + ": expected a number");
      }
      f.number = v;
    } else {
      f.values = SplitList(value);
      if (f.values.empty()) {
        return WsErrorJson(kSubscriptionFailed, "params." + key + ": expected a value");
      }
    }
    s.filters.push_back(std::move(f));
  }
  subscriptions_.push_back(std::move(s));
  return WsSubscribedJson(topic, subscriptions_.back().id);
}

std::vector<std::string> Socket::Handle(std::string_view text, std::int64_t* rejected_publish) {
  WsRequest req;
  int code = 0;
  std::string error;
  if (!ParseWsRequest(text, &req, &code, &error)) return {WsErrorJson(code, error)};
  if (req.event == "subscribe") {
    if (req.topic.empty()) return {WsErrorJson(kUnknownTopic, "topic: missing")};
    return {Subscribe(req.topic, req.params)};
  }
  if (req.event == "unsubscribe") {
    if (!req.subscription_id) {
      return {WsErrorJson(kUnsubscribeFailed, "subscription_id: missing")};
    }
    for (auto it = subscriptions_.begin(); it != subscriptions_.end(); ++it) {
      if (it->id != *req.subscription_id) continue;
      const std::string topic = TopicName(it->topic);
      subscriptions_.erase(it);
      return {WsUnsubscribedJson(topic, *req.subscription_id)};
    }
    return {WsErrorJson(kUnsubscribeFailed, "subscription_id: no subscription " +
                                                std::to_string(*req.subscription_id) +
                                                " on this connection")};
  }
  if (req.event == "message") {
    // Errors below answer no subscribe: under the compatibility switch they are only counted
    // (OMLOX.md section 8 rule 2).
    auto refuse = [&](int c, const std::string& why) -> std::vector<std::string> {
      if (rejected_publish != nullptr) ++*rejected_publish;
      if (options_.omit_subscription_id) return {};
      return {WsErrorJson(c, why)};
    };
    const std::optional<Topic> t = TopicFromName(req.topic);
    if (!t) return refuse(kUnknownTopic, "topic: unknown topic '" + req.topic + "'");
    if (*t != Topic::kLocationUpdates) {
      return refuse(kInvalidPayload, "topic: " + req.topic + " takes no messages from clients");
    }
    std::vector<Location> locations;
    if (!ParseLocations(req.payload.empty() ? "[]" : req.payload, true, &locations, &error)) {
      return refuse(kInvalidPayload, "payload" + error);
    }
    if (locations.empty()) return {};
    if (std::string why = publish_(std::move(locations)); !why.empty()) {
      return refuse(kInvalidPayload, why);
    }
    return {};
  }
  return {WsErrorJson(kUnknownEvent, "event: unknown event '" + req.event + "'")};
}

bool Socket::Matches(const Subscription& s, const Outbound::Item& item) {
  for (const Filter& f : s.filters) {
    const std::string& k = f.key;
    bool ok = true;
    if (k == "accuracy") {
      ok = item.accuracy && *item.accuracy <= *f.number;
    } else if (k == "floor") {
      ok = item.floor && *item.floor == *f.number;
    } else if (k == "provider_id") {
      ok = AnyOf(f.values, item.provider_id);
    } else if (k == "provider_type") {
      ok = AnyOf(f.values, item.provider_type);
    } else if (k == "source") {
      ok = AnyOf(f.values, item.source);
    } else if (k == "id" || k == "fence_id") {
      ok = AnyOf(f.values, item.id);
    } else if (k == "foreign_id") {
      ok = AnyOf(f.values, item.foreign_id);
    } else if (k == "trackable_id") {
      ok = false;
      for (const std::string& t : item.trackables) ok = ok || AnyOf(f.values, t);
    } else if (k == "event_type" || k == "collision_type") {
      ok = AnyOf(f.values, item.event_type);
    } else if (k == "object_type") {
      ok = AnyOf(f.values, item.object_type);
    } else if (k == "object_id_1" || k == "object_id_2") {
      ok = AnyOf(f.values, item.object_id_1) || AnyOf(f.values, item.object_id_2);
    }
    if (!ok) return false;
  }
  return true;
}

std::vector<std::string> Socket::Deliver(const Outbound& batch) const {
  std::vector<std::string> out;
  for (const Subscription& s : subscriptions_) {
    const std::size_t t = static_cast<std::size_t>(s.topic);
    const std::vector<Outbound::Item>& items = batch.items[t];
    if (items.empty()) continue;
    const std::optional<std::int64_t> sid =
        options_.omit_subscription_id ? std::nullopt : std::optional<std::int64_t>(s.id);
    if (s.filters.empty()) {
      out.push_back(WsMessageJson(TopicName(s.topic), sid, batch.all[t]));
      continue;
    }
    std::string payload;
    for (const Outbound::Item& item : items) {
      if (!Matches(s, item)) continue;
      payload.push_back(payload.empty() ? '[' : ',');
      payload.append(item.json);
    }
    if (payload.empty()) continue;
    payload.push_back(']');
    out.push_back(WsMessageJson(TopicName(s.topic), sid, payload));
  }
  return out;
}

}  // namespace rtls::server::omlox
