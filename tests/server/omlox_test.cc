// The omlox hub API v2 REST surface under /v2 (CONTRACT.md section 8, OMLOX.md section 7): every
// answer is also checked against docs/api/omlox-hub-2.0.0.json by the AnswerLog (test_harness.h).
#include <regex>

#include "server/omlox_wire.h"
#include "test_harness.h"

namespace rtls::server::testing {
namespace {

using nlohmann::json;

json Body(const httplib::Result& r, int status) {
  EXPECT_TRUE(r) << "no answer";
  if (!r) return nullptr;
  EXPECT_EQ(r->status, status) << r->body;
  if (r->body.empty()) return nullptr;
  return json::parse(r->body);
}

bool IsRfc3339Z(const std::string& s) {
  static const std::regex re(R"(^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}\.\d{3}Z$)");
  return std::regex_match(s, re);
}

int PostReport(ApiClient& client, const json& report) {
  const httplib::Result r = client.Post("/api/v1/reports", report.dump(), "application/json");
  return r ? r->status : 0;
}

json ProviderBody(const std::string& id) {
  return {{"id", id},
          {"type", "uwb"},
          {"name", "tag " + id},
          {"fence_timeout", 5000},
          {"exit_delay", 0},
          {"properties", {{"vendor", "acme"}}}};
}

json FenceBody(const std::string& zone_id) {
  return {{"region",
           {{"type", "Polygon"}, {"coordinates", {{{0, 0}, {5, 0}, {5, 5}, {0, 5}, {0, 0}}}}}},
          {"crs", "local"},
          {"zone_id", zone_id},
          {"name", "dock"},
          {"exit_tolerance", 0.5},
          {"tolerance_timeout", 2000},
          {"exit_delay", 1000}};
}

TEST(Omlox, ServesTheSiteFloorAsOneUwbZoneInItsLocalFrame) {
  TestServer server;
  auto client = server.Client();
  const json ids = Body(client->Get("/v2/zones"), 200);
  ASSERT_EQ(ids.size(), 1u);
  EXPECT_TRUE(omlox::IsUuid(ids[0].get<std::string>()));
  const json zone = Body(client->Get("/v2/zones/" + ids[0].get<std::string>()), 200);
  EXPECT_EQ(zone.at("type"), "uwb");
  EXPECT_EQ(zone.at("foreign_id"), "test-site");
  EXPECT_EQ(Body(client->Get("/v2/zones/summary"), 200).at(0), zone);
  const json missing = Body(client->Get("/v2/zones/00000000-0000-4000-8000-000000000000"), 404);
  EXPECT_EQ(missing.at("code"), 404);
  EXPECT_TRUE(missing.at("code").is_number_integer());
}

TEST(Omlox, OurZonesAreLocalFencesWithClosedRingsAndIntegerDurations) {
  TestServer server;
  auto client = server.Client();
  const std::string zone_id = Body(client->Get("/v2/zones"), 200).at(0);
  const json fences = Body(client->Get("/v2/fences/summary"), 200);
  ASSERT_EQ(fences.size(), 2u);  // Z1 and Z2 of the test site
  for (const json& f : fences) {
    EXPECT_TRUE(omlox::IsUuid(f.at("id").get<std::string>()));
    EXPECT_EQ(f.at("crs"), "local");
    EXPECT_EQ(f.at("zone_id"), zone_id);
    const json& ring = f.at("region").at("coordinates").at(0);
    ASSERT_GE(ring.size(), 4u);
    EXPECT_EQ(ring.front(), ring.back());
    EXPECT_TRUE(f.at("timeout").is_number_integer());
    EXPECT_TRUE(f.at("tolerance_timeout").is_number_integer());
    EXPECT_TRUE(f.at("exit_delay").is_number_integer());
  }
  // A site zone's fence cannot be deleted.
  EXPECT_EQ(
      Body(client->Delete("/v2/fences/" + fences[0].at("id").get<std::string>()), 404).at("code"),
      404);
}

TEST(Omlox, CreatesReadsReplacesAndDeletesAProvider) {
  TestServer server;
  auto client = server.Client();
  const json created = Body(
      client->Post("/v2/providers", ProviderBody("AABBCCDDEEFF0022").dump(), "application/json"),
      201);
  EXPECT_EQ(created.at("id"), "AABBCCDDEEFF0022");
  EXPECT_TRUE(created.at("fence_timeout").is_number_integer());
  EXPECT_EQ(created.at("properties").at("vendor"), "acme");
  EXPECT_EQ(Body(client->Post("/v2/providers", ProviderBody("AABBCCDDEEFF0022").dump(),
                              "application/json"),
                 400)
                .at("code"),
            400);
  json changed = ProviderBody("AABBCCDDEEFF0022");
  changed["name"] = "renamed";
  Body(client->Put("/v2/providers/AABBCCDDEEFF0022", changed.dump(), "application/json"), 204);
  EXPECT_EQ(Body(client->Get("/v2/providers/AABBCCDDEEFF0022"), 200).at("name"), "renamed");
  const json ids = Body(client->Get("/v2/providers"), 200);
  EXPECT_NE(std::find(ids.begin(), ids.end(), "AABBCCDDEEFF0022"), ids.end());
  Body(client->Delete("/v2/providers/AABBCCDDEEFF0022"), 204);
  Body(client->Get("/v2/providers/AABBCCDDEEFF0022"), 404);
}

TEST(Omlox, RefusesABadProviderNamingTheField) {
  TestServer server;
  auto client = server.Client();
  json bad = ProviderBody("X1");
  bad["type"] = "ble";
  const json e1 = Body(client->Post("/v2/providers", bad.dump(), "application/json"), 400);
  EXPECT_NE(e1.at("message").get<std::string>().find("type"), std::string::npos);
  bad = ProviderBody("X1");
  bad["fence_timeout"] = 100.5;
  const json e2 = Body(client->Post("/v2/providers", bad.dump(), "application/json"), 400);
  EXPECT_NE(e2.at("message").get<std::string>().find("fence_timeout"), std::string::npos);
  Body(client->Post("/v2/providers", "not json", "application/json"), 400);
}

TEST(Omlox, OurTagsAreUwbProvidersAndOurAgvsTrackablesWithTheirLocation) {
  TestServer server;
  auto client = server.Client();
  ASSERT_EQ(PostReport(*client, RangesReport("agv-1", 1765600000.25, 4.0, 6.0)), 202);
  server.Settle();
  const json provider = Body(client->Get("/v2/providers/agv-1"), 200);
  EXPECT_EQ(provider.at("type"), "uwb");
  const json location = Body(client->Get("/v2/providers/agv-1/location"), 200);
  EXPECT_EQ(location.at("provider_id"), "agv-1");
  EXPECT_EQ(location.at("crs"), "local");
  EXPECT_NEAR(location.at("position").at("coordinates").at(0).get<double>(), 4.0, 0.05);
  EXPECT_EQ(location.at("timestamp_generated"), "2025-12-13T04:26:40.250Z");
  EXPECT_TRUE(IsRfc3339Z(location.at("timestamp_generated")));
  EXPECT_EQ(location.at("source"), Body(client->Get("/v2/zones"), 200).at(0));
  ASSERT_EQ(location.at("trackables").size(), 1u);
  const std::string trackable = location.at("trackables").at(0);
  EXPECT_TRUE(omlox::IsUuid(trackable));
  const json t = Body(client->Get("/v2/trackables/" + trackable), 200);
  EXPECT_EQ(t.at("location_providers"), json::array({"agv-1"}));
  EXPECT_EQ(Body(client->Get("/v2/trackables/" + trackable + "/location"), 200), location);
  // The fix is in the site's zone Z1 (x < 10): its fence lists the provider.
  std::string z1;
  for (const json& f : Body(client->Get("/v2/fences/summary"), 200)) {
    if (f.at("foreign_id") == "Z1") z1 = f.at("id");
  }
  const json inside = Body(client->Get("/v2/fences/" + z1 + "/providers"), 200);
  ASSERT_EQ(inside.size(), 1u);
  EXPECT_EQ(inside[0].at("id"), "agv-1");
  EXPECT_EQ(Body(client->Get("/v2/fences/" + z1 + "/trackables"), 200).at(0).at("id"), trackable);
}

TEST(Omlox, CreatesATrackableWithAGeneratedUuidForTheNilOne) {
  TestServer server;
  auto client = server.Client();
  const json body = {{"id", "00000000-0000-0000-0000-000000000000"},
                     {"type", "virtual"},
                     {"name", "cart"},
                     {"location_providers", {"EXT-1"}},
                     {"radius", 0.5}};
  const json created = Body(client->Post("/v2/trackables", body.dump(), "application/json"), 201);
  const std::string id = created.at("id");
  EXPECT_TRUE(omlox::IsUuid(id));
  EXPECT_NE(id, "00000000-0000-0000-0000-000000000000");
  json changed = created;
  changed["name"] = "cart 2";
  Body(client->Put("/v2/trackables/" + id, changed.dump(), "application/json"), 200);
  EXPECT_EQ(Body(client->Get("/v2/trackables/" + id), 200).at("name"), "cart 2");
  const json ids = Body(client->Get("/v2/trackables"), 200);
  EXPECT_NE(std::find(ids.begin(), ids.end(), id), ids.end());
  Body(client->Delete("/v2/trackables/" + id), 204);
  Body(client->Get("/v2/trackables/" + id), 404);
}

TEST(Omlox, APushedLocationIsReadBackWithItsTrackable) {
  TestServer server;
  auto client = server.Client();
  const json trackable = {{"type", "virtual"}, {"location_providers", {"EXT-1"}}};
  const std::string tid =
      Body(client->Post("/v2/trackables", trackable.dump(), "application/json"), 201).at("id");
  const json loc = {{"position", {{"type", "Point"}, {"coordinates", {2.5, 3.5, 0.0}}}},
                    {"source", "foreign-rtls"},
                    {"provider_type", "uwb"},
                    {"provider_id", "EXT-1"},
                    {"timestamp_generated", "2026-12-19T10:00:00.500+01:00"},
                    {"accuracy", 0.3}};
  Body(client->Put("/v2/providers/EXT-1/location", loc.dump(), "application/json"), 204);
  const json back = Body(client->Get("/v2/providers/EXT-1/location"), 200);
  EXPECT_EQ(back.at("timestamp_generated"), "2026-12-19T09:00:00.500Z");
  EXPECT_EQ(back.at("trackables"), json::array({tid}));
  EXPECT_EQ(Body(client->Get("/v2/trackables/" + tid + "/location"), 200).at("provider_id"),
            "EXT-1");
  // The bulk form, and its refusal of a location without a zone in its time.
  json second = loc;
  second["provider_id"] = "EXT-2";
  Body(
      client->Put("/v2/providers/locations", json::array({loc, second}).dump(), "application/json"),
      204);
  EXPECT_EQ(Body(client->Get("/v2/providers/EXT-2"), 200).at("type"), "uwb");
  second["timestamp_generated"] = "2026-12-19T10:00:00";
  const json refused = Body(
      client->Put("/v2/providers/locations", json::array({loc, second}).dump(), "application/json"),
      400);
  EXPECT_NE(refused.at("message").get<std::string>().find("[1].timestamp_generated"),
            std::string::npos);
  const json open_ring = {
      {"region", {{"type", "Polygon"}, {"coordinates", {{{0, 0}, {1, 0}, {1, 1}}}}}}};
  Body(client->Post("/v2/fences", open_ring.dump(), "application/json"), 400);
}

TEST(Omlox, CreatedFencesSurviveARestart) {
  TestServer server;
  std::string id;
  {
    auto client = server.Client();
    const std::string zone_id = Body(client->Get("/v2/zones"), 200).at(0);
    const json created =
        Body(client->Post("/v2/fences", FenceBody(zone_id).dump(), "application/json"), 201);
    id = created.at("id");
    EXPECT_TRUE(created.at("tolerance_timeout").is_number_integer());
    EXPECT_EQ(created.at("exit_delay"), 1000);
  }
  server.Stop();
  Settings settings;
  settings.http.bind = "127.0.0.1";
  settings.web_root = server.dir() + "/no-web";
  server.Start(settings);
  auto client = server.Client();
  const json fence = Body(client->Get("/v2/fences/" + id), 200);
  EXPECT_EQ(fence.at("name"), "dock");
  EXPECT_EQ(fence.at("tolerance_timeout"), 2000);
  Body(client->Delete("/v2/fences/" + id), 204);
  Body(client->Get("/v2/fences/" + id), 404);
}

TEST(OmloxWire, WritesRfc3339WithMillisecondsAndZAndReadsOffsetsBack) {
  EXPECT_EQ(omlox::Rfc3339(1765600000.25), "2025-12-13T04:26:40.250Z");
  EXPECT_EQ(omlox::Rfc3339(1765600000.9996), "2025-12-13T04:26:41.000Z");
  EXPECT_DOUBLE_EQ(*omlox::ParseRfc3339("2025-12-13T04:26:40.25Z"), 1765600000.25);
  EXPECT_DOUBLE_EQ(*omlox::ParseRfc3339("2025-12-13T05:26:40Z") - 3600.0,
                   *omlox::ParseRfc3339("2025-12-13T05:26:40+01:00"));
  EXPECT_FALSE(omlox::ParseRfc3339("2025-12-13T04:26:40"));
  EXPECT_FALSE(omlox::ParseRfc3339("1765600000"));
}

TEST(OmloxWire, NameUuidsAreStableUuidsAndNewOnesDiffer) {
  EXPECT_EQ(omlox::NameUuid("a"), omlox::NameUuid("a"));
  EXPECT_NE(omlox::NameUuid("a"), omlox::NameUuid("b"));
  EXPECT_TRUE(omlox::IsUuid(omlox::NameUuid("a")));
  EXPECT_NE(omlox::NewUuid(), omlox::NewUuid());
  EXPECT_TRUE(omlox::IsUuid(omlox::NewUuid()));
}

}  // namespace
}  // namespace rtls::server::testing
