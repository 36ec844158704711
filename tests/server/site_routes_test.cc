// PUT /api/v1/site on a real server: the new site runs (engine, zones' predicted accuracy, the
// accuracy grid, the anchors' health, ingest validation, omlox fences) and replaces the site file;
// a bad one is a 400 naming the field and changes nothing.
#include <fstream>
#include <sstream>
#include <string>

#include "test_harness.h"

namespace rtls::server::testing {
namespace {

using nlohmann::json;

Settings WithTokens() {
  Settings s;
  s.tokens.ingest = "ing";
  s.tokens.admin = "adm";
  s.tokens.read = "rd";
  return s;
}

std::string ReadAll(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// The test site with BS3 moved to where it really hangs, (19.6, 20.3, 3), a fifth anchor BS5 in
// the middle and a third zone.
json NewSite() {
  json site = json::parse(kSiteJson);
  site["anchors"][2]["pos"] = {19.6, 20.3, 3.0};
  site["anchors"].push_back({{"id", "BS5"}, {"pos", {10.0, 10.0, 3.0}}});
  site["zones"].push_back(
      {{"id", "Z3"}, {"name", "Middle"}, {"polygon", {{8, 8}, {12, 8}, {12, 12}, {8, 12}}}});
  return site;
}

// Exact ranges of a tag at (x, y, 1) to the anchors of `site`.
json RangesTo(const json& site, const std::string& tag, double t, double x, double y) {
  json ranges = json::array();
  for (const json& a : site["anchors"]) {
    const core::Vec3 p(a["pos"][0].get<double>(), a["pos"][1].get<double>(),
                       a["pos"][2].get<double>());
    ranges.push_back({{"anchor", a["id"]}, {"d", (p - core::Vec3(x, y, 1.0)).norm()}});
  }
  return {{"type", "ranges"}, {"tag", tag}, {"t", t}, {"ranges", ranges}};
}

double GridMeanCep95(ApiClient* client) {
  auto grid = client->Get("/api/v1/accuracy/grid?step=1");
  EXPECT_TRUE(grid);
  if (!grid) return -1.0;
  EXPECT_EQ(grid->status, 200) << grid->body;
  return json::parse(grid->body)["mean_cep95"].get<double>();
}

TEST(SiteRoutes, PutReplacesTheRunningSiteAndItsFile) {
  TestServer server(WithTokens(), "", std::nullopt, /*site_file=*/true);
  auto admin = server.Client("adm");
  auto ingest = server.Client("ing");
  const double cep95_before = GridMeanCep95(admin.get());
  const json site = NewSite();

  // Before: BS5 is no anchor of the site.
  auto refused = ingest->Post("/api/v1/reports", RangesTo(site, "probe", 1765600000.0, 6, 7).dump(),
                              "application/json");
  ASSERT_TRUE(refused);
  ASSERT_EQ(refused->status, 202) << refused->body;
  EXPECT_NE(refused->body.find("unknown anchor"), std::string::npos) << refused->body;

  auto put = admin->Put("/api/v1/site", site.dump(2), "application/json");
  ASSERT_TRUE(put);
  ASSERT_EQ(put->status, 200) << put->body;
  const json answer = json::parse(put->body);
  EXPECT_EQ(answer["status"], "applied");
  EXPECT_EQ(answer["persisted"], true);
  ASSERT_EQ(answer["anchors"]["moved"].size(), 1u);
  EXPECT_EQ(answer["anchors"]["moved"][0]["id"], "BS3");
  // |(-0.4, 0.3, 0)| = 0.5 m.
  EXPECT_NEAR(answer["anchors"]["moved"][0]["moved"].get<double>(), 0.5, 1e-9);
  EXPECT_EQ(answer["anchors"]["added"], json::array({"BS5"}));
  EXPECT_EQ(answer["anchors"]["removed"], json::array());

  // The file holds the new site (what a restart reads), and GET answers it.
  core::Site from_file;
  ASSERT_TRUE(core::ParseSite(ReadAll(server.site_path()), &from_file).ok());
  ASSERT_EQ(from_file.anchors.size(), 5u);
  EXPECT_DOUBLE_EQ(from_file.anchors[2].pos.x(), 19.6);
  auto got = admin->Get("/api/v1/site");
  ASSERT_TRUE(got);
  const json running = json::parse(got->body);
  ASSERT_EQ(running["anchors"].size(), 5u);
  EXPECT_DOUBLE_EQ(running["anchors"][2]["pos"][1].get<double>(), 20.3);

  // Ingest checks against the new anchors, and the engine solves with the moved BS3: exact ranges
  // from the true places give the true position.
  auto accepted = ingest->Post(
      "/api/v1/reports", RangesTo(site, "probe", 1765600001.0, 6, 7).dump(), "application/json");
  ASSERT_TRUE(accepted);
  ASSERT_EQ(accepted->status, 202) << accepted->body;
  EXPECT_EQ(json::parse(accepted->body)["accepted"], 1) << accepted->body;
  server.Settle();
  auto tag = admin->Get("/api/v1/tags/probe");
  ASSERT_TRUE(tag);
  ASSERT_EQ(tag->status, 200) << tag->body;
  const json last = json::parse(tag->body)["last"];
  EXPECT_NEAR(last["x"].get<double>(), 6.0, 0.02) << tag->body;
  EXPECT_NEAR(last["y"].get<double>(), 7.0, 0.02) << tag->body;

  // Zones, their predicted accuracy and the accuracy grid are of the new site: a fifth anchor in
  // the middle lowers the mean predicted CEP95.
  auto zones = admin->Get("/api/v1/zones");
  ASSERT_TRUE(zones);
  const json z = json::parse(zones->body);
  ASSERT_EQ(z.size(), 3u);
  EXPECT_EQ(z[2]["id"], "Z3");
  EXPECT_GT(z[2]["stats"]["predicted"]["cep95"].get<double>(), 0.0);
  const double cep95_after = GridMeanCep95(admin.get());
  EXPECT_LT(cep95_after, cep95_before);

  // The anchors' health lists the new anchor; omlox lists the new zone's fence.
  auto anchors = admin->Get("/api/v1/anchors");
  ASSERT_TRUE(anchors);
  const json a = json::parse(anchors->body);
  ASSERT_EQ(a.size(), 5u);
  EXPECT_EQ(a[4]["id"], "BS5");
  auto fences = admin->Get("/v2/fences/summary");
  ASSERT_TRUE(fences);
  ASSERT_EQ(fences->status, 200) << fences->body;
  bool z3 = false;
  for (const json& f : json::parse(fences->body)) z3 = z3 || f.value("foreign_id", "") == "Z3";
  EXPECT_TRUE(z3) << fences->body;

  // A restart reads the replaced file.
  server.Stop();
  server.Start(WithTokens());
  auto again = server.Client("adm")->Get("/api/v1/site");
  ASSERT_TRUE(again);
  EXPECT_EQ(json::parse(again->body)["anchors"].size(), 5u);
}

TEST(SiteRoutes, PutRefusesABadSiteNamingTheFieldAndChangesNothing) {
  TestServer server(WithTokens(), "", std::nullopt, /*site_file=*/true);
  auto admin = server.Client("adm");
  const std::string file_before = ReadAll(server.site_path());
  auto site_before = admin->Get("/api/v1/site");
  ASSERT_TRUE(site_before);

  json bad_pos = NewSite();
  bad_pos["anchors"][1]["pos"] = {20.0, "x", 3.0};
  json duplicate = NewSite();
  duplicate["anchors"][4]["id"] = "BS1";
  json few = json::parse(kSiteJson);
  few["anchors"].erase(few["anchors"].begin(), few["anchors"].begin() + 2);
  const std::pair<std::string, std::string> cases[] = {
      {bad_pos.dump(), "anchors[1].pos"},
      {duplicate.dump(), "anchors[4].id"},
      {few.dump(), "anchors"},
      {"{\"bounds\": ", "site"},
      {"[1, 2]", "site"},
  };
  for (const auto& [body, field] : cases) {
    auto res = admin->Put("/api/v1/site", body, "application/json");
    ASSERT_TRUE(res);
    EXPECT_EQ(res->status, 400) << body << " -> " << res->body;
    const json error = json::parse(res->body);
    EXPECT_EQ(error["code"], "invalid_site") << res->body;
    EXPECT_EQ(error["field"], field) << res->body;
    EXPECT_EQ(error["error"].get<std::string>().rfind(field, 0), 0u) << res->body;
  }
  // Only the admin token may replace the site.
  auto as_ingest = server.Client("ing")->Put("/api/v1/site", NewSite().dump(), "application/json");
  ASSERT_TRUE(as_ingest);
  EXPECT_EQ(as_ingest->status, 403);
  auto anonymous = server.Client()->Put("/api/v1/site", NewSite().dump(), "application/json");
  ASSERT_TRUE(anonymous);
  EXPECT_EQ(anonymous->status, 401);

  EXPECT_EQ(ReadAll(server.site_path()), file_before);
  auto site_after = admin->Get("/api/v1/site");
  ASSERT_TRUE(site_after);
  EXPECT_EQ(site_after->body, site_before->body);
}

TEST(SiteRoutes, PutWithoutASiteFileAppliesAndSaysItIsNotPersisted) {
  TestServer server(WithTokens());  // the site given in memory
  auto put = server.Client("adm")->Put("/api/v1/site", NewSite().dump(), "application/json");
  ASSERT_TRUE(put);
  ASSERT_EQ(put->status, 200) << put->body;
  EXPECT_EQ(json::parse(put->body)["persisted"], false);
  auto got = server.Client("adm")->Get("/api/v1/site");
  ASSERT_TRUE(got);
  EXPECT_EQ(json::parse(got->body)["anchors"].size(), 5u);
}

}  // namespace
}  // namespace rtls::server::testing
