// The WebSocket port end to end with a real Beast client: /ws/live (snapshot, batched fixes after
// ingest, subscribe, zone events) and /ws/ingest (one reply per frame), tokens on the handshake.
#include <gtest/gtest.h>

#include <set>

#include "test_harness.h"

namespace rtls::server {
namespace {

using nlohmann::json;
using testing::PostReports;
using testing::RangesReport;
using testing::TestServer;
using testing::WsClient;

constexpr double kT0 = 1765600000.0;

std::set<std::string> TagsOf(const json& message) {
  std::set<std::string> tags;
  for (const json& f : message.at("fixes")) tags.insert(f.at("tag").get<std::string>());
  return tags;
}

TEST(ServerWs, LiveSendsASnapshotThenTheFixesOfNewReports) {
  TestServer server;
  ASSERT_EQ(PostReports(server, RangesReport("agv-1", kT0, 5, 5)), 202);
  server.Settle();
  WsClient client;
  ASSERT_TRUE(client.Connect(server.ws_port(), "/ws/live"));
  const auto snapshot = client.ReadType("snapshot");
  ASSERT_TRUE(snapshot);
  ASSERT_EQ(snapshot->at("fixes").size(), 1u);
  EXPECT_EQ(snapshot->at("fixes").at(0).at("tag"), "agv-1");

  ASSERT_EQ(PostReports(server, RangesReport("agv-1", kT0 + 1, 5.2, 5)), 202);
  // The first fix may come once more in the batch that was open when the client connected; the
  // new one follows.
  bool got_new = false;
  for (int i = 0; i < 3 && !got_new; ++i) {
    const auto fixes = client.ReadType("fixes");
    ASSERT_TRUE(fixes);
    for (const json& f : fixes->at("fixes")) {
      EXPECT_EQ(f.at("tag"), "agv-1");
      if (f.at("t").get<double>() == kT0 + 1) got_new = true;
    }
  }
  EXPECT_TRUE(got_new);
}

TEST(ServerWs, SubscribeNarrowsTheFeedToTheGivenTags) {
  TestServer server;
  WsClient client;
  ASSERT_TRUE(client.Connect(server.ws_port(), "/ws/live"));
  ASSERT_TRUE(client.ReadType("snapshot"));
  ASSERT_TRUE(client.Write(R"({"type":"subscribe","tags":["ref-1"]})"));
  // The server answers a subscribe with a snapshot of what the client now watches.
  ASSERT_TRUE(client.ReadType("snapshot"));
  // One body, two tags: only ref-1 comes through.
  json body = json::array({RangesReport("agv-1", kT0, 3, 3), RangesReport("ref-1", kT0, 5, 5)});
  ASSERT_EQ(PostReports(server, body), 202);
  const auto fixes = client.ReadType("fixes");
  ASSERT_TRUE(fixes);
  EXPECT_EQ(TagsOf(*fixes), std::set<std::string>{"ref-1"});
}

TEST(ServerWs, ZoneEventsReachLiveClients) {
  TestServer server;
  WsClient client;
  ASSERT_TRUE(client.Connect(server.ws_port(), "/ws/live"));
  ASSERT_TRUE(client.ReadType("snapshot"));
  // A walk from the left zone into the right one, well past the 0.3 m hysteresis.
  json body = json::array();
  for (int i = 0; i <= 16; ++i)
    body.push_back(RangesReport("walker", kT0 + 0.25 * i, 6.0 + 0.5 * i, 10.0));
  ASSERT_EQ(PostReports(server, body), 202);
  const auto zone = client.ReadType("zone");
  ASSERT_TRUE(zone);
  EXPECT_EQ(zone->at("tag"), "walker");
  EXPECT_TRUE(zone->at("event") == "enter" || zone->at("event") == "exit");
  EXPECT_TRUE(zone->at("t").is_number());
}

TEST(ServerWs, IngestRepliesToEachFrameWithAcceptedAndRejected) {
  TestServer server;
  WsClient client;
  ASSERT_TRUE(client.Connect(server.ws_port(), "/ws/ingest"));
  json frame = json::array({RangesReport("agv-1", kT0, 5, 5), json{{"type", "ranges"}}});
  ASSERT_TRUE(client.Write(frame.dump()));
  const auto reply_text = client.Read();
  ASSERT_TRUE(reply_text);
  const json reply = json::parse(*reply_text);
  EXPECT_EQ(reply.at("accepted"), 1);
  ASSERT_EQ(reply.at("rejected").size(), 1u);
  EXPECT_EQ(reply.at("rejected").at(0).at("index"), 1);

  ASSERT_TRUE(client.Write("not json"));
  const json error = json::parse(*client.Read());
  EXPECT_EQ(error.at("code"), "invalid_json");

  server.Settle();
  const auto track = server.Client()->Get("/api/v1/tags/agv-1/track");
  EXPECT_EQ(json::parse(track->body).at("points").size(), 1u);
}

TEST(ServerWs, HandshakesNeedTheirTokenByHeaderOrQuery) {
  Settings settings;
  settings.tokens.ingest = "in";
  settings.tokens.read = "rd";
  TestServer server(settings);
  int status = 0;
  WsClient anonymous;
  EXPECT_FALSE(anonymous.Connect(server.ws_port(), "/ws/live", "", &status));
  EXPECT_EQ(status, 401);
  WsClient wrong_kind;
  EXPECT_FALSE(wrong_kind.Connect(server.ws_port(), "/ws/ingest", "rd", &status));
  EXPECT_EQ(status, 403);
  WsClient by_header;
  EXPECT_TRUE(by_header.Connect(server.ws_port(), "/ws/live", "rd"));
  EXPECT_TRUE(by_header.ReadType("snapshot"));
  WsClient by_query;
  EXPECT_TRUE(by_query.Connect(server.ws_port(), "/ws/ingest?token=in"));
  ASSERT_TRUE(by_query.Write(RangesReport("agv-1", kT0, 5, 5).dump()));
  const auto reply = by_query.Read();
  ASSERT_TRUE(reply);
  EXPECT_EQ(json::parse(*reply).at("accepted"), 1);
}

TEST(ServerWs, AnUnknownPathIsRefused) {
  TestServer server;
  WsClient client;
  int status = 0;
  EXPECT_FALSE(client.Connect(server.ws_port(), "/ws/other", "", &status));
  EXPECT_EQ(status, 404);
}

TEST(ServerWs, AClientThatDoesNotReadIsDroppedWithoutHoldingUpOthers) {
  Settings settings;
  // A 200 kB bound: a few of the ~100 kB batches below.
  settings.ws.send_queue_bytes = 200 * 1024;
  TestServer server(settings);
  WsClient stalled;  // connects, then never reads
  ASSERT_TRUE(stalled.Connect(server.ws_port(), "/ws/live", "", nullptr, 4096));
  WsClient reader;
  ASSERT_TRUE(reader.Connect(server.ws_port(), "/ws/live"));
  ASSERT_TRUE(reader.ReadType("snapshot"));
  // Big batches until the stalled client's socket buffers and its 2-message queue overflow.
  bool dropped = false;
  for (int round = 0; round < 100 && !dropped; ++round) {
    json body = json::array();
    for (int k = 0; k < 300; ++k) {
      body.push_back(RangesReport("t" + std::to_string(k), kT0 + round, 2 + 0.05 * k, 3));
    }
    ASSERT_EQ(PostReports(server, body), 202);
    server.Settle();
    // The reader keeps getting every batch all along: read until this round's last tag arrives.
    bool got_round = false;
    while (!got_round) {
      const auto fixes = reader.ReadType("fixes");
      ASSERT_TRUE(fixes) << "round " << round;
      for (const json& f : fixes->at("fixes")) {
        if (f.at("tag") == "t299" && f.at("t").get<double>() == kT0 + round) got_round = true;
      }
    }
    dropped = server.server().metrics().ws_dropped_slow.load() > 0;
  }
  EXPECT_TRUE(dropped);
}

}  // namespace
}  // namespace rtls::server
