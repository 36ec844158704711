// The REST side end to end: a real server in-process on free ports with a temporary SQLite file,
// talked to over loopback with httplib::Client. Every read of CONTRACT.md section 3, every report
// type, each class of error, tokens, backpressure, restart on the same db and the export round
// trip.
#include <gtest/gtest.h>

#include <algorithm>
#include <fstream>
#include <sstream>

#include "test_harness.h"

namespace rtls::server {
namespace {

using nlohmann::json;
using testing::Eventually;
using testing::RangesReport;
using testing::TdoaReport;
using testing::TestServer;
using testing::TwrReports;

constexpr double kT0 = 1765600000.0;

json Parse(const httplib::Result& r) {
  EXPECT_TRUE(r) << "no answer";
  if (!r) return json();
  json j = json::parse(r->body, nullptr, false);
  EXPECT_FALSE(j.is_discarded()) << r->body;
  return j;
}

void ExpectErrorJson(const httplib::Result& r, int status, const std::string& mentions = "") {
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, status) << r->body;
  const json j = json::parse(r->body, nullptr, false);
  ASSERT_TRUE(j.is_object()) << r->body;
  EXPECT_TRUE(j.contains("error") && j.at("error").is_string()) << r->body;
  EXPECT_TRUE(j.contains("code") && j.at("code").is_string()) << r->body;
  if (!mentions.empty()) {
    EXPECT_NE(j.at("error").get<std::string>().find(mentions), std::string::npos) << r->body;
  }
}

httplib::Result Post(rtls::server::testing::ApiClient& client, const json& body) {
  return client.Post("/api/v1/reports", body.dump(), "application/json");
}

json Track(rtls::server::testing::ApiClient& client, const std::string& tag,
           const std::string& query = "") {
  return Parse(client.Get(("/api/v1/tags/" + tag + "/track" + query).c_str()));
}

TEST(ServerHttp, ServesTheSiteAsLoadedAndTheConfigWithItsPorts) {
  TestServer server;
  auto client = server.Client();
  const json site = Parse(client->Get("/api/v1/site"));
  EXPECT_EQ(site.at("name"), "test-site");
  EXPECT_EQ(site.at("anchors").size(), 4u);
  EXPECT_EQ(site.at("zones").size(), 2u);
  const json config = Parse(client->Get("/api/v1/config"));
  EXPECT_EQ(config.at("http_port"), server.http_port());
  EXPECT_EQ(config.at("ws_port"), server.ws_port());
  EXPECT_TRUE(config.at("version").is_string());
  EXPECT_TRUE(config.at("solver").is_object());
}

TEST(ServerHttp, IngestedRangesBecomePositionsTagsAndATrack) {
  TestServer server;
  auto client = server.Client();
  json body = json::array();
  for (int i = 0; i < 10; ++i)
    body.push_back(RangesReport("agv-1", kT0 + 0.1 * i, 4.0 + 0.05 * i, 6.0));
  const auto posted = Post(*client, body);
  ASSERT_TRUE(posted);
  ASSERT_EQ(posted->status, 202) << posted->body;
  const json reply = Parse(posted);
  EXPECT_EQ(reply.at("accepted"), 10);
  EXPECT_TRUE(reply.at("rejected").empty());
  server.Settle();

  const json positions = Parse(client->Get("/api/v1/positions"));
  ASSERT_EQ(positions.size(), 1u) << positions.dump();
  EXPECT_EQ(positions[0].at("tag"), "agv-1");
  // Exact ranges: the last fix sits at (4.45, 6) within the tracker's lag (a few cm).
  EXPECT_NEAR(positions[0].at("x").get<double>(), 4.45, 0.2);
  EXPECT_NEAR(positions[0].at("y").get<double>(), 6.0, 0.2);
  EXPECT_EQ(positions[0].at("source"), "ranges");
  EXPECT_EQ(positions[0].at("zone"), "Z1");

  const json tags = Parse(client->Get("/api/v1/tags"));
  bool found = false;
  for (const json& t : tags) {
    if (t.at("id") == "agv-1") {
      found = true;
      EXPECT_EQ(t.at("kind"), "agv");
      EXPECT_TRUE(t.at("last").is_object());
    }
    if (t.at("id") == "pallet-1") {
      EXPECT_TRUE(t.at("last").is_null());
    }
  }
  EXPECT_TRUE(found) << tags.dump();

  const json tag = Parse(client->Get("/api/v1/tags/agv-1"));
  EXPECT_EQ(tag.at("id"), "agv-1");
  EXPECT_FALSE(tag.contains("item"));

  const json track = Track(*client, "agv-1");
  EXPECT_EQ(track.at("tag"), "agv-1");
  ASSERT_EQ(track.at("points").size(), 10u);
  EXPECT_TRUE(track.at("next").is_null());
  const json& points = track.at("points");
  for (std::size_t i = 1; i < points.size(); ++i) {
    EXPECT_LT(points.at(i - 1).at("t").get<double>(), points.at(i).at("t").get<double>());
  }
}

TEST(ServerHttp, TrackPagesOnWithNext) {
  TestServer server;
  auto client = server.Client();
  json body = json::array();
  for (int i = 0; i < 7; ++i) body.push_back(RangesReport("agv-1", kT0 + i, 5.0, 5.0 + 0.1 * i));
  ASSERT_EQ(Post(*client, body)->status, 202);
  server.Settle();
  std::vector<double> times;
  std::string query = "?limit=3";
  for (int page = 0; page < 5; ++page) {
    const json track = Track(*client, "agv-1", query);
    for (const json& p : track.at("points")) times.push_back(p.at("t").get<double>());
    if (track.at("next").is_null()) break;
    std::ostringstream next;
    next.precision(17);
    next << track.at("next").get<double>();
    query = "?limit=3&from=" + next.str();
  }
  ASSERT_EQ(times.size(), 7u);
  for (int i = 0; i < 7; ++i) EXPECT_DOUBLE_EQ(times[i], kT0 + i);
}

TEST(ServerHttp, IngestsEveryReportType) {
  TestServer server;
  auto client = server.Client();
  // TWR double-sided in ticks, double-sided in seconds, single-sided in seconds and ticks: four
  // epochs of one tag each, a later t closes the previous epoch, and the engine's window the last.
  struct Variant {
    bool ticks;
    bool double_sided;
  };
  const Variant variants[] = {{true, true}, {false, true}, {false, false}, {true, false}};
  json twr = json::array();
  for (int i = 0; i < 4; ++i) {
    for (const json& r : TwrReports("twr-" + std::to_string(i), kT0, 8.0, 12.0, variants[i].ticks,
                                    variants[i].double_sided)) {
      twr.push_back(r);
    }
  }
  const json twr_reply = Parse(Post(*client, twr));
  EXPECT_EQ(twr_reply.at("accepted"), 16) << twr_reply.dump();
  EXPECT_TRUE(twr_reply.at("rejected").empty()) << twr_reply.dump();

  json tdoa = json::array(
      {TdoaReport("tdoa-a", kT0, 12.0, 7.0, false), TdoaReport("tdoa-p", kT0, 12.0, 7.0, true)});
  const json tdoa_reply = Parse(Post(*client, tdoa));
  EXPECT_EQ(tdoa_reply.at("accepted"), 2) << tdoa_reply.dump();

  ASSERT_TRUE(Eventually([&] {
    const json positions = Parse(client->Get("/api/v1/positions"));
    return positions.size() == 6u;
  })) << Parse(client->Get("/api/v1/positions")).dump();
  const json positions = Parse(client->Get("/api/v1/positions"));
  for (const json& fix : positions) {
    const std::string tag = fix.at("tag");
    SCOPED_TRACE(tag);
    if (tag.rfind("twr-", 0) == 0) {
      EXPECT_EQ(fix.at("source"), "twr");
      // Ticks round to 15.65 ps (~5 mm of range): the fix is within a few cm.
      EXPECT_NEAR(fix.at("x").get<double>(), 8.0, 0.1);
      EXPECT_NEAR(fix.at("y").get<double>(), 12.0, 0.1);
    } else {
      EXPECT_EQ(fix.at("source"), "tdoa");
      EXPECT_NEAR(fix.at("x").get<double>(), 12.0, 0.1);
      EXPECT_NEAR(fix.at("y").get<double>(), 7.0, 0.1);
    }
  }
}

TEST(ServerHttp, AcceptsNdjsonBodies) {
  TestServer server;
  auto client = server.Client();
  std::string body;
  for (int i = 0; i < 3; ++i) body += RangesReport("agv-1", kT0 + i, 3, 3).dump() + "\n";
  body += "{broken\n";
  const auto r = client->Post("/api/v1/reports", body, "application/x-ndjson");
  ASSERT_TRUE(r);
  EXPECT_EQ(r->status, 202);
  const json reply = Parse(r);
  EXPECT_EQ(reply.at("accepted"), 3);
  ASSERT_EQ(reply.at("rejected").size(), 1u);
  EXPECT_EQ(reply.at("rejected").at(0).at("index"), 3);
}

TEST(ServerHttp, AnswersEachClassOfErrorAsJsonNamingTheProblem) {
  Settings settings;
  settings.limits.max_body_bytes = 4096;
  TestServer server(settings);
  auto client = server.Client();
  ExpectErrorJson(client->Post("/api/v1/reports", "this is not json", "application/json"), 400,
                  "JSON");
  ExpectErrorJson(client->Post("/api/v1/reports", std::string(5000, ' '), "application/json"), 413);
  ExpectErrorJson(client->Get("/api/v1/nothing-here"), 404, "/api/v1/nothing-here");
  ExpectErrorJson(client->Get("/api/v1/tags/agv-1/track?from=abc"), 400, "from");
  ExpectErrorJson(client->Get("/api/v1/tags/agv-1/track?to=inf"), 400, "to");
  ExpectErrorJson(client->Get("/api/v1/tags/agv-1/track?limit=0"), 400, "limit");
  ExpectErrorJson(client->Get("/api/v1/tags/agv-1/track?limit=100001"), 400, "limit");
  ExpectErrorJson(client->Get("/api/v1/export?format=xml"), 400, "format");
  ExpectErrorJson(client->Get("/api/v1/export?tags=ok,bad%20id"), 400, "tags");
  ExpectErrorJson(client->Get("/api/v1/tags/nobody"), 404, "nobody");

  // A bad report is listed by index with its field; the others are accepted.
  json body = json::array({RangesReport("agv-1", kT0, 5, 5), RangesReport("agv-1", kT0 + 1, 5, 5)});
  body[1]["ranges"][2]["d"] = "far";
  const auto r = Post(*client, body);
  ASSERT_EQ(r->status, 202);
  const json reply = Parse(r);
  EXPECT_EQ(reply.at("accepted"), 1);
  ASSERT_EQ(reply.at("rejected").size(), 1u);
  EXPECT_EQ(reply.at("rejected").at(0).at("index"), 1);
  EXPECT_EQ(reply.at("rejected").at(0).at("error"), "[1].ranges[2].d: expected a finite number");
}

TEST(ServerHttp, TokensGuardIngestAndReadsWith401And403) {
  Settings settings;
  settings.tokens.ingest = "ingest-secret";
  settings.tokens.read = "read-secret";
  TestServer server(settings);
  const json body = RangesReport("agv-1", kT0, 5, 5);
  ExpectErrorJson(Post(*server.Client(), body), 401);
  ExpectErrorJson(Post(*server.Client("wrong"), body), 401);
  ExpectErrorJson(Post(*server.Client("read-secret"), body), 403);
  EXPECT_EQ(Post(*server.Client("ingest-secret"), body)->status, 202);

  ExpectErrorJson(server.Client()->Get("/api/v1/positions"), 401);
  ExpectErrorJson(server.Client("ingest-secret")->Get("/api/v1/positions"), 403);
  EXPECT_EQ(server.Client("read-secret")->Get("/api/v1/positions")->status, 200);
  ExpectErrorJson(server.Client()->Get("/metrics"), 401);
  // Liveness stays open for probes.
  EXPECT_EQ(server.Client()->Get("/healthz")->status, 200);
}

TEST(ServerHttp, ABodyBeyondTheEngineQueueIsRefusedWith503AndRetryAfter) {
  Settings settings;
  settings.engine_queue_capacity = 3;
  TestServer server(settings);
  auto client = server.Client();
  json body = json::array();
  for (int i = 0; i < 5; ++i) body.push_back(RangesReport("agv-1", kT0 + i, 5, 5));
  const auto r = Post(*client, body);
  ExpectErrorJson(r, 503, "overloaded");
  EXPECT_EQ(r->get_header_value("Retry-After"), "1");
  server.Settle();
  // Nothing of a refused body was accepted.
  EXPECT_TRUE(Track(*client, "agv-1").at("points").empty());
  const std::string metrics = client->Get("/metrics")->body;
  EXPECT_NE(metrics.find("rtls_ingest_503_total 1"), std::string::npos) << metrics;
}

TEST(ServerHttp, ZonesCarryPredictedMeasuredAndLiveStats) {
  TestServer server;
  auto client = server.Client();
  json body = json::array();
  // The reference tag at its surveyed point gives the zone measured statistics.
  for (int i = 0; i < 5; ++i) body.push_back(RangesReport("ref-1", kT0 + i, 5, 5));
  ASSERT_EQ(Post(*client, body)->status, 202);
  server.Settle();
  const json zones = Parse(client->Get("/api/v1/zones"));
  ASSERT_EQ(zones.size(), 2u);
  EXPECT_EQ(zones[0].at("id"), "Z1");
  EXPECT_EQ(zones[0].at("name"), "Left");
  EXPECT_EQ(zones[0].at("polygon").size(), 4u);
  const json& stats = zones[0].at("stats");
  for (const char* key : {"predicted", "measured", "live"}) EXPECT_TRUE(stats.contains(key)) << key;
  EXPECT_TRUE(stats.at("predicted").contains("rmse"));
  EXPECT_TRUE(stats.at("measured").contains("within"));
  EXPECT_TRUE(stats.at("live").contains("fixes_per_s"));
}

TEST(ServerHttp, HealthAndMetricsReportTheCounters) {
  TestServer server;
  auto client = server.Client();
  ASSERT_EQ(Post(*client, RangesReport("agv-1", kT0, 5, 5))->status, 202);
  server.Settle();
  const auto health = client->Get("/healthz");
  EXPECT_EQ(health->status, 200);
  EXPECT_EQ(Parse(health).at("status"), "ok");
  const auto metrics = client->Get("/metrics");
  ASSERT_EQ(metrics->status, 200);
  EXPECT_NE(metrics->get_header_value("Content-Type").find("text/plain"), std::string::npos);
  for (const char* line :
       {"rtls_reports_accepted_total 1", "rtls_fixes_total 1", "rtls_engine_queue_depth 0",
        "rtls_db_write_latency_avg_ms", "rtls_ws_clients 0", "rtls_ingest_503_total 0"}) {
    EXPECT_NE(metrics->body.find(line), std::string::npos) << line << "\n" << metrics->body;
  }
}

TEST(ServerHttp, ItemsAddTheirStaticEstimate) {
  TestServer server;
  auto client = server.Client();
  json body = json::array();
  for (int i = 0; i < 20; ++i) body.push_back(RangesReport("pallet-1", kT0 + i, 14, 9));
  ASSERT_EQ(Post(*client, body)->status, 202);
  server.Settle();
  const json tag = Parse(client->Get("/api/v1/tags/pallet-1"));
  EXPECT_EQ(tag.at("kind"), "item");
  ASSERT_TRUE(tag.contains("item")) << tag.dump();
  if (tag.at("item").is_object()) {
    EXPECT_NEAR(tag.at("item").at("pos").at(0).get<double>(), 14.0, 0.2);
    EXPECT_NEAR(tag.at("item").at("pos").at(1).get<double>(), 9.0, 0.2);
    EXPECT_TRUE(tag.at("item").contains("sigma"));
    EXPECT_TRUE(tag.at("item").contains("shelf"));
  }
}

// An item's state and level (contract v1.1) are stored: with each of its fixes (track, ndjson and
// GeoJSON export carry them) and in its item record, which answers the tag after a restart.
TEST(ServerHttp, AnItemsStateAndLevelAreStoredWithItsFixesAndAnswerAfterARestart) {
  // The test site plus a shelf 0.3 m north of pallet-1 (at 14, 9, height 1.0) with levels at 0,
  // 0.6 and 1.8 m: the item stands on level 1 (0.6 <= 1.0 < 1.8).
  core::Site site = testing::TestSite();
  site.shelves.push_back(core::Shelf{
      "R1", {{13.0, 9.3}, {15.0, 9.3}, {15.0, 9.8}, {13.0, 9.8}}, 2.4, {0.0, 0.6, 1.8}});
  testing::TempDir dir;
  const std::string db = dir.path() + "/items.db";
  json first_item;
  {
    TestServer server(Settings{}, db, site);
    auto client = server.Client();
    json body = json::array();
    for (int i = 0; i < 20; ++i) body.push_back(RangesReport("pallet-1", kT0 + i, 14, 9));
    ASSERT_EQ(Post(*client, body)->status, 202);
    server.Settle();
    first_item = Parse(client->Get("/api/v1/tags/pallet-1")).at("item");
    ASSERT_TRUE(first_item.is_object()) << first_item.dump();
    // 19 s at rest (rest_time 2 s): at_rest, on R1's level 1.
    EXPECT_EQ(first_item.at("state"), "at_rest");
    EXPECT_EQ(first_item.at("level"), 1);
    EXPECT_EQ(first_item.at("shelf"), "R1");
    server.Stop();
  }
  TestServer server(Settings{}, db, site);
  auto client = server.Client();
  // The engine has not seen the item since the restart: the answer is the stored record's.
  const json item = Parse(client->Get("/api/v1/tags/pallet-1")).at("item");
  ASSERT_TRUE(item.is_object()) << item.dump();
  EXPECT_EQ(item, first_item);
  // Every stored fix carries the state it was made in: the first settling, the last at_rest.
  const json points = Track(*client, "pallet-1").at("points");
  ASSERT_EQ(points.size(), 20u);
  for (const json& p : points) {
    ASSERT_TRUE(p.contains("item")) << p.dump();
    EXPECT_EQ(p.at("item").at("level"), 1) << p.dump();
  }
  EXPECT_EQ(points.front().at("item").at("state"), "settling");
  EXPECT_EQ(points.back().at("item").at("state"), "at_rest");
  const auto nd = client->Get("/api/v1/export?tags=pallet-1&format=ndjson");
  ASSERT_EQ(nd->status, 200);
  std::istringstream lines(nd->body);
  std::string line;
  std::vector<json> exported;
  while (std::getline(lines, line)) exported.push_back(json::parse(line));
  ASSERT_EQ(exported.size(), 20u);
  EXPECT_EQ(exported.back().at("item"), points.back().at("item"));
  const auto geo = client->Get("/api/v1/export?tags=pallet-1&format=geojson");
  ASSERT_EQ(geo->status, 200);
  const json features = json::parse(geo->body).at("features");
  ASSERT_EQ(features.size(), 20u);
  EXPECT_EQ(features.back().at("properties").at("item"), points.back().at("item"));
  // A stored fix of a tag that is not an item has none.
  ASSERT_EQ(Post(*client, RangesReport("agv-1", kT0 + 30, 6, 6))->status, 202);
  server.Settle();
  const json agv = Track(*client, "agv-1").at("points");
  ASSERT_EQ(agv.size(), 1u);
  EXPECT_FALSE(agv[0].contains("item"));
}

TEST(ServerHttp, ExportRoundTripsInEveryFormatAndMatchesTheTrack) {
  TestServer server;
  auto client = server.Client();
  json body = json::array();
  for (int i = 0; i < 6; ++i) {
    body.push_back(RangesReport("agv-1", kT0 + i, 4.0 + i, 6.0));
    body.push_back(RangesReport("ref-1", kT0 + i, 5.0, 5.0));
  }
  ASSERT_EQ(Post(*client, body)->status, 202);
  server.Settle();
  const json track = Track(*client, "agv-1");
  ASSERT_EQ(track.at("points").size(), 6u);

  const auto nd = client->Get("/api/v1/export?tags=agv-1&format=ndjson");
  ASSERT_EQ(nd->status, 200);
  std::istringstream lines(nd->body);
  std::string line;
  std::vector<json> exported;
  while (std::getline(lines, line)) {
    if (!line.empty()) exported.push_back(json::parse(line));
  }
  ASSERT_EQ(exported.size(), 6u);
  for (std::size_t i = 0; i < exported.size(); ++i)
    EXPECT_EQ(exported[i], track.at("points").at(i)) << i;

  const auto csv = client->Get("/api/v1/export?tags=agv-1,ref-1&format=csv");
  ASSERT_EQ(csv->status, 200);
  EXPECT_NE(csv->get_header_value("Content-Type").find("text/csv"), std::string::npos);
  std::istringstream rows(csv->body);
  std::getline(rows, line);
  EXPECT_EQ(line, "tag,t,x,y,z,cov_xx,cov_xy,cov_yy,zone,anchors,residual,source,filtered");
  int agv_rows = 0;
  int ref_rows = 0;
  std::string last_tag;
  while (std::getline(rows, line)) {
    if (line.empty()) continue;
    const std::string tag = line.substr(0, line.find(','));
    EXPECT_GE(tag, last_tag) << "rows ordered by tag";
    last_tag = tag;
    if (tag == "agv-1") {
      // t and x read back to the track's numbers.
      std::istringstream fields(line);
      std::string f;
      std::getline(fields, f, ',');
      std::getline(fields, f, ',');
      EXPECT_DOUBLE_EQ(std::stod(f), track.at("points").at(agv_rows).at("t").get<double>());
      std::getline(fields, f, ',');
      EXPECT_NEAR(std::stod(f), track.at("points").at(agv_rows).at("x").get<double>(), 1e-9);
      ++agv_rows;
    }
    if (tag == "ref-1") ++ref_rows;
  }
  EXPECT_EQ(agv_rows, 6);
  EXPECT_EQ(ref_rows, 6);

  const auto geo = client->Get("/api/v1/export?tags=agv-1&format=geojson");
  ASSERT_EQ(geo->status, 200);
  const json fc = json::parse(geo->body);
  EXPECT_EQ(fc.at("type"), "FeatureCollection");
  ASSERT_EQ(fc.at("features").size(), 6u);
  for (std::size_t i = 0; i < 6; ++i) {
    const json& f = fc.at("features").at(i);
    const json& point = track.at("points").at(i);
    EXPECT_EQ(f.at("geometry").at("type"), "Point");
    EXPECT_NEAR(f.at("geometry").at("coordinates").at(0).get<double>(), point.at("x").get<double>(),
                1e-9);
    EXPECT_DOUBLE_EQ(f.at("properties").at("t").get<double>(), point.at("t").get<double>());
    EXPECT_EQ(f.at("properties").at("tag"), "agv-1");
  }

  const auto smoothed = client->Get("/api/v1/export?tags=agv-1&format=ndjson&smoothed=1");
  ASSERT_EQ(smoothed->status, 200);
  EXPECT_FALSE(smoothed->body.empty());
  const auto ranged = client->Get(("/api/v1/export?format=ndjson&from=" + std::to_string(kT0 + 2) +
                                   "&to=" + std::to_string(kT0 + 3))
                                      .c_str());
  ASSERT_EQ(ranged->status, 200);
  EXPECT_EQ(std::count(ranged->body.begin(), ranged->body.end(), '\n'), 4);  // 2 tags x 2 times
}

TEST(ServerHttp, ARestartOnTheSameDbKeepsTheAcceptedFixes) {
  testing::TempDir dir;
  const std::string db = dir.path() + "/kept.db";
  {
    TestServer first(Settings{}, db);
    json body = json::array();
    for (int i = 0; i < 5; ++i) body.push_back(RangesReport("agv-1", kT0 + i, 6, 6));
    ASSERT_EQ(Post(*first.Client(), body)->status, 202);
    // No settle: a clean stop must flush everything accepted by itself.
    first.Stop();
  }
  TestServer second(Settings{}, db);
  auto client = second.Client();
  EXPECT_EQ(Track(*client, "agv-1").at("points").size(), 5u);
  const json positions = Parse(client->Get("/api/v1/positions"));
  ASSERT_EQ(positions.size(), 1u);
  EXPECT_DOUBLE_EQ(positions[0].at("t").get<double>(), kT0 + 4);
}

TEST(ServerHttp, ServesTheWebFolderWithContentTypesAndNoTraversal) {
  testing::TempDir web;
  std::ofstream(web.path() + "/index.html") << "<!doctype html><title>map</title>";
  std::ofstream(web.path() + "/app.js") << "console.log(1);";
  Settings settings;
  settings.web_root = web.path();
  TestServer server(settings);
  auto client = server.Client();
  const auto index = client->Get("/");
  ASSERT_EQ(index->status, 200);
  EXPECT_NE(index->get_header_value("Content-Type").find("text/html"), std::string::npos);
  const auto js = client->Get("/app.js");
  ASSERT_EQ(js->status, 200);
  EXPECT_NE(js->get_header_value("Content-Type").find("javascript"), std::string::npos);
  const auto escape = client->Get("/../../etc/passwd");
  ASSERT_TRUE(escape);
  EXPECT_GE(escape->status, 400);
  EXPECT_EQ(escape->body.find("root:"), std::string::npos);
}

}  // namespace
}  // namespace rtls::server
