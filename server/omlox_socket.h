// The omlox WebSocket protocol of /v2/ws/socket (OMLOX.md section 5) without its transport: one
// Socket per connection holds that connection's subscriptions, answers each message the client
// sends (subscribe, unsubscribe, message) and picks, from each batch of engine output, the
// messages its subscriptions want. The batch (Outbound) is encoded once for every connection.
// server/ws_server.cc carries the text frames (unfragmented: one frame per message).
//
// Topics: location_updates (out: every fix, as a Location; in: a client may publish Locations,
// which enter the engine like a REST push), fence_events (our zone events on the site zones'
// fences, and the created fences' with their tolerances and delays), trackable_motions (the fixes
// of trackables' providers), collision_events (AGV-person proximity, core/proximity.h). Filters
// (params, values as strings or numbers; a list of values may be given comma-separated):
// location_updates provider_id, provider_type, source, accuracy
// (<=), floor; trackable_motions id, provider_id, accuracy, floor; fence_events fence_id,
// foreign_id, provider_id, trackable_id, event_type, object_type; collision_events object_id_1,
// object_id_2, collision_type, floor; crs must be "local" and zone_id our Zone's id (no projection
// yet). Not thread safe: one connection's strand owns its Socket.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/engine.h"
#include "server/omlox_model.h"

namespace rtls::server::omlox {

class Hub;

enum class Topic { kLocationUpdates, kFenceEvents, kTrackableMotions, kCollisionEvents };
constexpr std::size_t kTopics = 4;
const char* TopicName(Topic topic);
std::optional<Topic> TopicFromName(std::string_view name);

// One batch of engine output as omlox payload items, each encoded once, with what the filters
// look at.
struct Outbound {
  struct Item {
    std::string json;
    std::string provider_id;
    std::string provider_type;
    std::string source;
    std::string id;  // motion: the trackable; fence event: the fence
    std::string foreign_id;
    std::vector<std::string> trackables;  // fence event: the provider's trackables
    std::string event_type;  // fence event: region_entry | region_exit; collision: its type
    std::string object_type;
    std::string object_id_1;
    std::string object_id_2;
    std::optional<double> accuracy;
    std::optional<double> floor;
  };
  std::array<std::vector<Item>, kTopics> items;
  std::array<std::string, kTopics> all;  // "[...]" of every item of the topic
  bool empty() const;
};

// The omlox view of one EngineOutput-like batch: `events` are our zone events (the site zones'
// fences), `fence_events` those of the fences created through the API (Hub::TrackFences). Reads
// the hub's trackables once.
std::shared_ptr<const Outbound> BuildOutbound(const Hub& hub, const std::vector<core::Fix>& fixes,
                                              const std::vector<core::ZoneEvent>& events,
                                              const std::vector<FenceEvent>& fence_events,
                                              const std::vector<core::ProximityEvent>& proximity);

struct SocketOptions {
  // OMLOX.md section 8 rules 1 and 2 (settings omlox.omit_subscription_id).
  bool omit_subscription_id = false;
  std::string zone_id;  // our Zone's id: the one zone_id a subscription may name
  std::size_t max_subscriptions = 256;
};

class Socket {
 public:
  // Takes the Locations a client publishes on location_updates; "" when accepted, else why not
  // (answered with 10005 unless omit_subscription_id).
  using Publish = std::function<std::string(std::vector<Location>)>;

  Socket(SocketOptions options, Publish publish);

  // The answers to one text message of the client (zero or more JSON texts). `rejected_publish`
  // (optional) is incremented for a published payload that was refused.
  std::vector<std::string> Handle(std::string_view text, std::int64_t* rejected_publish = nullptr);
  // The messages of this connection's subscriptions in `batch`.
  std::vector<std::string> Deliver(const Outbound& batch) const;
  std::size_t subscriptions() const { return subscriptions_.size(); }

 private:
  struct Filter {
    std::string key;
    std::vector<std::string> values;  // any of them
    std::optional<double> number;     // accuracy (<=), floor (==)
  };
  struct Subscription {
    std::int64_t id = 0;
    Topic topic = Topic::kLocationUpdates;
    std::vector<Filter> filters;
  };
  static bool Matches(const Subscription& s, const Outbound::Item& item);
  std::string Subscribe(const std::string& topic, const std::map<std::string, std::string>& params);

  SocketOptions options_;
  Publish publish_;
  std::vector<Subscription> subscriptions_;
  std::int64_t next_id_ = 1;
};

}  // namespace rtls::server::omlox
