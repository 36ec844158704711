// The omlox WebSocket /v2/ws/socket on the HTTP port (OMLOX.md section 5, CONTRACT.md section 8)
// end to end with a Beast client: every event and topic, the filters, locations published on the
// socket and pushed over REST entering the engine, fence events from our zones, collision events
// from AGV-person proximity, and the compatibility switch. Every message received is checked
// against docs/api/omlox-hub-2.0.0.json (the wrapper against its event's schema, each payload item
// against its topic's object) by the AnswerLog (test_harness.h).
#include <gtest/gtest.h>

#include <algorithm>
#include <string>

#include "raw_client.h"
#include "server/omlox_wire.h"
#include "test_harness.h"

namespace rtls::server {
namespace {

using nlohmann::json;
using testing::PostReports;
using testing::RangesReport;
using testing::TestServer;
using testing::WsClient;

constexpr double kT0 = 1765600000.0;

std::string ZoneId(TestServer& server) {
  const auto r = server.Client()->Get("/v2/zones");
  EXPECT_TRUE(r && r->status == 200);
  return r ? json::parse(r->body).at(0).get<std::string>() : "";
}

// The next message whose event is `event` (and topic `topic`, when given), parsed; skips others.
std::optional<json> Next(WsClient& ws, const std::string& event, const std::string& topic = "") {
  for (int i = 0; i < 200; ++i) {
    std::optional<std::string> text = ws.Read();
    if (!text) return std::nullopt;
    json j = json::parse(*text, nullptr, false);
    if (!j.is_object() || j.value("event", "") != event) continue;
    if (!topic.empty() && j.value("topic", "") != topic) continue;
    return j;
  }
  return std::nullopt;
}

std::int64_t Subscribe(WsClient& ws, const std::string& topic, const json& params = nullptr) {
  json msg = {{"event", "subscribe"}, {"topic", topic}};
  if (!params.is_null()) msg["params"] = params;
  EXPECT_TRUE(ws.Write(msg.dump()));
  const std::optional<json> ack = Next(ws, "subscribed");
  EXPECT_TRUE(ack) << topic;
  if (!ack) return -1;
  EXPECT_EQ(ack->at("topic"), topic);
  EXPECT_TRUE(ack->at("subscription_id").is_number_integer()) << ack->dump();
  return ack->at("subscription_id").get<std::int64_t>();
}

json LocationAt(const std::string& provider, const std::string& source, double t, double x,
                double y) {
  return {{"position", {{"type", "Point"}, {"coordinates", {x, y, 1.0}}}},
          {"source", source},
          {"provider_type", "uwb"},
          {"provider_id", provider},
          {"timestamp_generated", omlox::Rfc3339(t)},
          {"accuracy", 0.2}};
}

bool Connect(WsClient& ws, TestServer& server) {
  return ws.Connect(server.http_port(), "/v2/ws/socket");
}

TEST(OmloxSocket, LocationUpdatesReachASubscriberOnTheHttpPortFilteredByProvider) {
  TestServer server;
  WsClient ws;
  ASSERT_TRUE(Connect(ws, server)) << "the socket is served on the REST port";
  const std::int64_t sid = Subscribe(ws, "location_updates", {{"provider_id", "agv-1"}});
  // Two tags report; the subscription names one.
  ASSERT_EQ(PostReports(server, json::array({RangesReport("walker-9", kT0, 12, 12),
                                             RangesReport("agv-1", kT0, 4, 6)})),
            202);
  const std::optional<json> msg = Next(ws, "message", "location_updates");
  ASSERT_TRUE(msg);
  EXPECT_EQ(msg->at("subscription_id"), sid);
  ASSERT_EQ(msg->at("payload").size(), 1u) << msg->dump();
  const json& loc = msg->at("payload").at(0);
  EXPECT_EQ(loc.at("provider_id"), "agv-1");
  EXPECT_EQ(loc.at("source"), ZoneId(server));
  EXPECT_EQ(loc.at("crs"), "local");
  EXPECT_NEAR(loc.at("position").at("coordinates").at(0).get<double>(), 4.0, 0.05);
  EXPECT_EQ(loc.at("timestamp_generated"), omlox::Rfc3339(kT0));
  ASSERT_EQ(loc.at("trackables").size(), 1u);  // agv-1 is a trackable of the site
}

// One WebSocket frame's head as the server sent it (servers do not mask).
struct FrameHead {
  bool fin = false;
  int opcode = 0;
  std::uint64_t length = 0;
};

// The next whole frame in `client`'s buffer (reading as needed), its payload in `payload`.
std::optional<FrameHead> ReadFrame(testing::RawClient& client, std::string* payload) {
  std::string& b = client.buffer();
  for (;;) {
    if (b.size() >= 2) {
      FrameHead h;
      h.fin = (static_cast<unsigned char>(b[0]) & 0x80) != 0;
      h.opcode = static_cast<unsigned char>(b[0]) & 0x0f;
      std::size_t head = 2;
      h.length = static_cast<unsigned char>(b[1]) & 0x7f;
      if (h.length == 126) head = 4;
      if (h.length == 127) head = 10;
      if (b.size() >= head) {
        if (head > 2) {
          h.length = 0;
          for (std::size_t i = 2; i < head; ++i)
            h.length = h.length << 8 | static_cast<unsigned char>(b[i]);
        }
        if (b.size() >= head + h.length) {
          *payload = b.substr(head, static_cast<std::size_t>(h.length));
          b.erase(0, head + static_cast<std::size_t>(h.length));
          return h;
        }
      }
    }
    if (!client.Read()) return std::nullopt;
  }
}

// A client's text frame (masked, as clients must; the mask 0 keeps the bytes as they are).
std::string ClientTextFrame(const std::string& text) {
  std::string f;
  f.push_back(static_cast<char>(0x81));
  EXPECT_LT(text.size(), 126u);
  f.push_back(static_cast<char>(0x80 | text.size()));
  f.append(4, '\0');
  return f + text;
}

TEST(OmloxSocket, ALargeMessageIsOneFrame) {
  TestServer server;
  testing::RawClient client(server.http_port());
  ASSERT_TRUE(client.connected());
  ASSERT_TRUE(
      client.Send("GET /v2/ws/socket HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n"
                  "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                  "Sec-WebSocket-Version: 13\r\n\r\n"));
  const std::string head = client.ReadResponse();
  ASSERT_EQ(head.rfind("HTTP/1.1 101", 0), 0u) << head;
  ASSERT_TRUE(client.Send(ClientTextFrame(R"({"event":"subscribe","topic":"location_updates"})")));
  std::string payload;
  std::optional<FrameHead> frame = ReadFrame(client, &payload);
  ASSERT_TRUE(frame);
  EXPECT_NE(payload.find("subscribed"), std::string::npos);
  // 100 tags in one body: one batch, one message of some 40 kB, far beyond Beast's 4 kB write
  // buffer (which would split it into frames with auto_fragment on).
  json body = json::array();
  for (int i = 0; i < 100; ++i) body.push_back(RangesReport("w" + std::to_string(i), kT0, 5, 5));
  ASSERT_EQ(PostReports(server, body), 202);
  // Every message a single final text frame, holding a whole JSON message; the 100 Locations may
  // come in one batch or a few.
  std::size_t locations = 0;
  std::uint64_t largest = 0;
  while (locations < 100) {
    frame = ReadFrame(client, &payload);
    ASSERT_TRUE(frame);
    EXPECT_EQ(frame->opcode, 1) << "a text frame";
    EXPECT_TRUE(frame->fin) << "the whole message in its first frame";
    const json msg = json::parse(payload);
    ASSERT_EQ(msg.at("event"), "message");
    locations += msg.at("payload").size();
    largest = std::max(largest, frame->length);
  }
  EXPECT_GT(largest, 4096u) << "a message longer than Beast's write buffer was tested";
}

TEST(OmloxSocket, AnswersEveryEventAndItsErrors) {
  TestServer server;
  WsClient ws;
  ASSERT_TRUE(Connect(ws, server));
  auto error_of = [&](const json& msg) {
    EXPECT_TRUE(ws.Write(msg.dump()));
    const std::optional<json> e = Next(ws, "error");
    EXPECT_TRUE(e) << msg.dump();
    return e ? *e : json();
  };
  EXPECT_EQ(error_of({{"event", "dance"}}).at("code"), 10000);
  EXPECT_EQ(error_of(json::array({1, 2})).at("code"), 10000);
  const json unknown_topic = error_of({{"event", "subscribe"}, {"topic", "weather"}});
  EXPECT_EQ(unknown_topic.at("code"), 10001);
  EXPECT_NE(unknown_topic.at("description").get<std::string>().find("weather"), std::string::npos);
  const json bad_param = error_of(
      {{"event", "subscribe"}, {"topic", "location_updates"}, {"params", {{"accuracy", "x"}}}});
  EXPECT_EQ(bad_param.at("code"), 10002);
  EXPECT_NE(bad_param.at("description").get<std::string>().find("params.accuracy"),
            std::string::npos);
  EXPECT_EQ(error_of({{"event", "subscribe"},
                      {"topic", "location_updates"},
                      {"params", {{"crs", "EPSG:4326"}}}})
                .at("code"),
            10002);
  EXPECT_EQ(error_of({{"event", "unsubscribe"}, {"subscription_id", 99}}).at("code"), 10003);
  // A published payload that is not Locations: 10005 naming the field.
  const json bad_payload = error_of({{"event", "message"},
                                     {"topic", "location_updates"},
                                     {"payload", json::array({{{"provider_id", "x"}}})}});
  EXPECT_EQ(bad_payload.at("code"), 10005);
  EXPECT_NE(bad_payload.at("description").get<std::string>().find("payload[0].position"),
            std::string::npos)
      << bad_payload.dump();
  EXPECT_EQ(error_of({{"event", "message"}, {"topic", "fence_events"}, {"payload", json::array()}})
                .at("code"),
            10005);
  // Subscribe twice to one topic (two ids), unsubscribe one: answered with its id and topic.
  const std::int64_t a = Subscribe(ws, "fence_events");
  const std::int64_t b = Subscribe(ws, "fence_events", {{"fence_id", "none"}});
  EXPECT_NE(a, b);
  ASSERT_TRUE(ws.Write(json{{"event", "unsubscribe"}, {"subscription_id", a}}.dump()));
  const std::optional<json> gone = Next(ws, "unsubscribed");
  ASSERT_TRUE(gone);
  EXPECT_EQ(gone->at("subscription_id"), a);
  EXPECT_EQ(gone->at("topic"), "fence_events");
  EXPECT_EQ(error_of({{"event", "unsubscribe"}, {"subscription_id", a}}).at("code"), 10003);
}

TEST(OmloxSocket, PublishedAndPushedLocationsEnterTheEngineAndRaiseFenceEvents) {
  TestServer server;
  const std::string zone = ZoneId(server);
  WsClient watcher;
  ASSERT_TRUE(Connect(watcher, server));
  Subscribe(watcher, "location_updates", {{"provider_id", "EXT-9"}});
  // The fence of our zone Z1 (foreign_id Z1), by the mandatory fence_id filter.
  auto fences = server.Client()->Get("/v2/fences/summary");
  ASSERT_TRUE(fences && fences->status == 200);
  std::string z1_fence;
  for (const json& f : json::parse(fences->body)) {
    if (f.value("foreign_id", "") == "Z1") z1_fence = f.at("id");
  }
  ASSERT_FALSE(z1_fence.empty());
  WsClient events;
  ASSERT_TRUE(Connect(events, server));
  Subscribe(events, "fence_events", {{"fence_id", z1_fence}});

  // Published on the socket by another client (no subscription needed), in Z1.
  WsClient publisher;
  ASSERT_TRUE(Connect(publisher, server));
  ASSERT_TRUE(publisher.Write(json{{"event", "message"},
                                   {"topic", "location_updates"},
                                   {"payload", json::array({LocationAt("EXT-9", zone, kT0, 3, 4)})}}
                                  .dump()));
  const std::optional<json> echoed = Next(watcher, "message", "location_updates");
  ASSERT_TRUE(echoed) << "the published location came back out of the engine";
  EXPECT_EQ(echoed->at("payload").at(0).at("provider_id"), "EXT-9");
  EXPECT_NEAR(echoed->at("payload").at(0).at("accuracy").get<double>(), 0.2, 1e-9);
  const std::optional<json> entry = Next(events, "message", "fence_events");
  ASSERT_TRUE(entry);
  EXPECT_EQ(entry->at("payload").at(0).at("event_type"), "region_entry");
  EXPECT_EQ(entry->at("payload").at(0).at("fence_id"), z1_fence);
  EXPECT_EQ(entry->at("payload").at(0).at("provider_id"), "EXT-9");
  // The engine's fix of it, as our own API shows it.
  server.Settle();
  auto tag = server.Client()->Get("/api/v1/tags/EXT-9");
  ASSERT_TRUE(tag && tag->status == 200) << (tag ? tag->body : "");
  EXPECT_EQ(json::parse(tag->body).at("last").at("source"), "position");

  // Pushed over REST into Z2: Z1 is left.
  auto client = server.Client();
  auto put = client->Put("/v2/providers/EXT-9/location",
                         LocationAt("EXT-9", zone, kT0 + 1, 15, 4).dump(), "application/json");
  ASSERT_TRUE(put);
  EXPECT_EQ(put->status, 204) << put->body;
  const std::optional<json> exit = Next(events, "message", "fence_events");
  ASSERT_TRUE(exit);
  EXPECT_EQ(exit->at("payload").at(0).at("event_type"), "region_exit");
  // A location from another RTLS's frame is kept and served back, not put into ours.
  put = client->Put("/v2/providers/EXT-9/location",
                    LocationAt("EXT-9", "other-rtls", kT0 + 2, 3, 4).dump(), "application/json");
  ASSERT_TRUE(put && put->status == 204);
  server.Settle();
  tag = server.Client()->Get("/api/v1/tags/EXT-9");
  ASSERT_TRUE(tag && tag->status == 200);
  EXPECT_NEAR(json::parse(tag->body).at("last").at("x").get<double>(), 15.0, 1e-9);
  auto back = client->Get("/v2/providers/EXT-9/location");
  ASSERT_TRUE(back && back->status == 200);
  EXPECT_EQ(json::parse(back->body).at("source"), "other-rtls");
}

TEST(OmloxSocket, CreatedFencesRaiseEntryAndTheirDelayedExit) {
  TestServer server;
  const std::string zone = ZoneId(server);
  auto client = server.Client();
  const json fence = {{"region",
                       {{"type", "Polygon"},
                        {"coordinates", {{{12, 12}, {16, 12}, {16, 16}, {12, 16}, {12, 12}}}}}},
                      {"crs", "local"},
                      {"zone_id", zone},
                      {"name", "charger"},
                      {"exit_delay", 200}};
  auto created = client->Post("/v2/fences", fence.dump(), "application/json");
  ASSERT_TRUE(created && created->status == 201);
  const std::string id = json::parse(created->body).at("id");
  WsClient ws;
  ASSERT_TRUE(Connect(ws, server));
  Subscribe(ws, "fence_events", {{"fence_id", id}});
  auto put = [&](double t, double x) {
    auto r = client->Put("/v2/providers/EXT-5/location", LocationAt("EXT-5", zone, t, x, 14).dump(),
                         "application/json");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 204) << r->body;
  };
  put(kT0, 14);
  const std::optional<json> entry = Next(ws, "message", "fence_events");
  ASSERT_TRUE(entry);
  EXPECT_EQ(entry->at("payload").at(0).at("event_type"), "region_entry");
  EXPECT_EQ(entry->at("payload").at(0).at("fence_id"), id);
  put(kT0 + 1, 18);  // out: the exit follows after the fence's exit_delay without a way back
  const std::optional<json> exit = Next(ws, "message", "fence_events");
  ASSERT_TRUE(exit);
  EXPECT_EQ(exit->at("payload").at(0).at("event_type"), "region_exit");
  EXPECT_EQ(exit->at("payload").at(0).at("provider_id"), "EXT-5");
}

TEST(OmloxSocket, TrackableMotionsFollowTheTrackablesProviders) {
  TestServer server;
  auto trackables = server.Client()->Get("/v2/trackables/summary");
  ASSERT_TRUE(trackables && trackables->status == 200);
  std::string agv;
  for (const json& t : json::parse(trackables->body)) {
    if (t.value("name", "") == "agv-1") agv = t.at("id");
  }
  ASSERT_FALSE(agv.empty());
  WsClient ws;
  ASSERT_TRUE(Connect(ws, server));
  Subscribe(ws, "trackable_motions", {{"id", agv}});
  ASSERT_EQ(PostReports(server, json::array({RangesReport("walker-9", kT0, 12, 12),
                                             RangesReport("agv-1", kT0, 6, 6)})),
            202);
  const std::optional<json> msg = Next(ws, "message", "trackable_motions");
  ASSERT_TRUE(msg);
  ASSERT_EQ(msg->at("payload").size(), 1u);
  EXPECT_EQ(msg->at("payload").at(0).at("id"), agv);
  EXPECT_EQ(msg->at("payload").at(0).at("location").at("provider_id"), "agv-1");
}

TEST(OmloxSocket, CompatibilitySwitchLeavesTheSubscriptionIdOutAndAnswersNoPublishError) {
  Settings settings;
  settings.omlox.omit_subscription_id = true;
  TestServer server(settings);
  WsClient ws;
  ASSERT_TRUE(Connect(ws, server));
  Subscribe(ws, "location_updates");
  ASSERT_TRUE(ws.Write(json{{"event", "message"},
                            {"topic", "location_updates"},
                            {"payload", json::array({{{"provider_id", "x"}}})}}
                           .dump()));
  // The next message is the answer to this unknown event: no 10005 came before it.
  ASSERT_TRUE(ws.Write(json{{"event", "dance"}}.dump()));
  const std::optional<std::string> next = ws.Read();
  ASSERT_TRUE(next);
  EXPECT_EQ(json::parse(*next).at("code"), 10000) << *next;
  ASSERT_EQ(PostReports(server, RangesReport("agv-1", kT0, 4, 6)), 202);
  const std::optional<json> msg = Next(ws, "message", "location_updates");
  ASSERT_TRUE(msg);
  EXPECT_FALSE(msg->contains("subscription_id")) << msg->dump();
  auto metrics = server.Client()->Get("/metrics");
  ASSERT_TRUE(metrics);
  EXPECT_NE(metrics->body.find("rtls_omlox_publish_refused_total 1"), std::string::npos);
}

core::Site SiteWithAPerson() {
  core::Site site = testing::TestSite();
  core::TagInfo person;
  person.id = "person-1";
  person.kind = core::TagKind::kPerson;
  site.tags.push_back(person);
  return site;
}

TEST(OmloxSocket, CollisionEventsBetweenAnAgvAndAPersonOnBothFeedsAndInMetrics) {
  Settings settings;
  settings.engine.proximity.distance = 2.0;
  settings.engine.proximity.hysteresis = 0.5;
  TestServer server(settings, "", SiteWithAPerson());
  const std::string zone = ZoneId(server);
  WsClient omlox_ws;
  ASSERT_TRUE(Connect(omlox_ws, server));
  Subscribe(omlox_ws, "collision_events");
  WsClient live;
  ASSERT_TRUE(live.Connect(server.ws_port(), "/ws/live"));
  ASSERT_TRUE(live.ReadType("snapshot"));
  auto client = server.Client();
  auto push = [&](double t, double person_x) {
    const json body = json::array(
        {LocationAt("agv-1", zone, t, 5, 5), LocationAt("person-1", zone, t, person_x, 5)});
    auto r = client->Put("/v2/providers/locations", body.dump(), "application/json");
    ASSERT_TRUE(r);
    ASSERT_EQ(r->status, 204) << r->body;
  };
  push(kT0, 6.0);  // 1 m apart: close
  const std::optional<json> start = Next(omlox_ws, "message", "collision_events");
  ASSERT_TRUE(start);
  const json& c = start->at("payload").at(0);
  EXPECT_EQ(c.at("collision_type"), "collision_start");
  ASSERT_EQ(c.at("collisions").size(), 2u);
  EXPECT_TRUE(omlox::IsUuid(c.at("collisions").at(0).at("id").get<std::string>()));
  EXPECT_NEAR(c.at("center_distance").get<double>(), 1.0, 1e-9);
  const std::optional<json> live_start = live.ReadType("proximity");
  ASSERT_TRUE(live_start);
  EXPECT_EQ(live_start->at("phase"), "start");
  EXPECT_EQ(live_start->at("agv"), "agv-1");
  EXPECT_EQ(live_start->at("person"), "person-1");
  push(kT0 + 1, 7.2);  // 2.2 m: within the hysteresis, still close
  push(kT0 + 2, 9.0);  // 4 m: apart
  std::optional<json> end;
  while ((end = Next(omlox_ws, "message", "collision_events"))) {
    const std::string type = end->at("payload").back().at("collision_type");
    if (type == "collision_end") break;
    EXPECT_EQ(type, "colliding");
  }
  ASSERT_TRUE(end);
  EXPECT_TRUE(end->at("payload").back().contains("end_time"));
  server.Settle();
  auto metrics = client->Get("/metrics");
  ASSERT_TRUE(metrics);
  EXPECT_NE(metrics->body.find("rtls_proximity_starts_total 1"), std::string::npos);
  EXPECT_NE(metrics->body.find("rtls_proximity_ends_total 1"), std::string::npos);
}

}  // namespace
}  // namespace rtls::server
