// POST /api/v1/accuracy/grid's per-zone comparison: each zone of a candidate site with its
// predicted CEP95 before (the running site) and after (the candidate), computed as the engine
// predicts its zones (the same figures GET ?zone=ID gives for the running site).
#include <string>

#include "test_harness.h"

namespace rtls::server::testing {
namespace {

using nlohmann::json;

json Get(TestServer& server, const std::string& path) {
  auto res = server.Client()->Get(path);
  EXPECT_TRUE(res);
  if (!res) return json();
  EXPECT_EQ(res->status, 200) << res->body;
  return json::parse(res->body);
}

json Post(TestServer& server, const std::string& path, const json& site) {
  auto res = server.Client()->Post(path, site.dump(), "application/json");
  EXPECT_TRUE(res);
  if (!res) return json();
  EXPECT_EQ(res->status, 200) << res->body;
  return json::parse(res->body);
}

TEST(AccuracyRoutes, PostAnswersEveryZoneBeforeAndAfter) {
  TestServer server;
  json site = Get(server, "/api/v1/site");
  // The candidate: BS3 (20, 20) moved to (10, 25), outside the hall's right half, and a new zone.
  json candidate = site;
  candidate["anchors"][2]["pos"] = json::array({10.0, 25.0, 3.0});
  candidate["zones"].push_back(
      {{"id", "Z3"}, {"name", "Top"}, {"polygon", {{0, 15}, {20, 15}, {20, 20}, {0, 20}}}});
  const json answer = Post(server, "/api/v1/accuracy/grid", candidate);
  ASSERT_TRUE(answer.contains("zones")) << answer.dump().substr(0, 300);
  const json& zones = answer["zones"];
  ASSERT_EQ(zones.size(), 3u);
  for (int k = 0; k < 2; ++k) {
    const json& z = zones[static_cast<std::size_t>(k)];
    const std::string id = z["id"];
    // Before: the running site's zone prediction, exactly as GET ?zone=ID (the engine's 1 m cells).
    const json running = Get(server, "/api/v1/accuracy/grid?zone=" + id);
    EXPECT_DOUBLE_EQ(z["before"]["cep95"].get<double>(), running["mean_cep95"].get<double>()) << id;
    EXPECT_EQ(z["before"]["covered"], running["covered"]) << id;
    // After: the candidate's, as its own POST ?zone=ID.
    const json mine = Post(server, "/api/v1/accuracy/grid?zone=" + id, candidate);
    EXPECT_DOUBLE_EQ(z["after"]["cep95"].get<double>(), mine["mean_cep95"].get<double>()) << id;
    EXPECT_FALSE(mine.contains("zones"));  // a zone's grid has no comparison
  }
  EXPECT_EQ(zones[0]["id"], "Z1");
  EXPECT_EQ(zones[1]["name"], "Right");
  // The right half lost its corner anchor: worse there.
  EXPECT_GT(zones[1]["after"]["cep95"].get<double>(), zones[1]["before"]["cep95"].get<double>());
  // A zone the running site does not have: no before.
  EXPECT_EQ(zones[2]["id"], "Z3");
  EXPECT_TRUE(zones[2]["before"].is_null());
  EXPECT_GT(zones[2]["after"]["cells"].get<int>(), 0);
  // The same site: every zone unchanged.
  const json same = Post(server, "/api/v1/accuracy/grid", site);
  for (const json& z : same["zones"]) {
    EXPECT_DOUBLE_EQ(z["before"]["cep95"].get<double>(), z["after"]["cep95"].get<double>());
  }
}

}  // namespace
}  // namespace rtls::server::testing
