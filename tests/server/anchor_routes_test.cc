// The anchors' endpoints on a real server: anchor_ranges ingest, POST /api/v1/anchors/survey, GET
// /api/v1/anchors, per-anchor /metrics, anchor events on /ws/live and the webhook.
#include <atomic>
#include <mutex>
#include <string>
#include <vector>

#include "server/codec.h"
#include "test_harness.h"

namespace rtls::server::testing {
namespace {

using nlohmann::json;

Settings WithTokens() {
  Settings s;
  s.tokens.ingest = "ing";
  s.tokens.admin = "adm";
  return s;
}

// BS3 really hangs at (19.6, 20.3, 3); the site file says (20, 20, 3).
const core::Vec3 kTrue[4] = {{0, 0, 3}, {20, 0, 3}, {19.6, 20.3, 3}, {0, 20, 3}};

json AnchorRanges(int from, double t) {
  json r = {
      {"type", "anchor_ranges"}, {"anchor", kAnchorIds[from]}, {"t", t}, {"ranges", json::array()}};
  for (int j = 0; j < 4; ++j) {
    if (j == from) continue;
    r["ranges"].push_back({{"anchor", kAnchorIds[j]}, {"d", (kTrue[from] - kTrue[j]).norm()}});
  }
  return r;
}

TEST(AnchorRangesCodec, DecodesAnchorRangesApartFromTheEngineMeasurements) {
  const core::Site site = TestSite();
  DecodeContext context;
  context.site = &site;
  const std::string body = R"([
    {"type": "anchor_ranges", "anchor": "BS1", "t": 1765600000.5, "ranges": [{"anchor": "BS2", "d": 20.01}, {"anchor": "BS4", "d": 19.98}]},
    {"type": "ranges", "tag": "agv-1", "t": 1765600000.5, "ranges": [{"anchor": "BS1", "d": 3}, {"anchor": "BS2", "d": 4}, {"anchor": "BS3", "d": 5}]}
  ])";
  const DecodeResult r = DecodeReports(body, false, context);
  ASSERT_EQ(r.error, DecodeError::kNone);
  EXPECT_EQ(r.total, 2u);
  EXPECT_TRUE(r.rejected.empty());
  ASSERT_EQ(r.measurements.size(), 1u);
  ASSERT_EQ(r.anchor_ranges.size(), 1u);
  EXPECT_EQ(r.anchor_ranges_index[0], 0u);
  EXPECT_EQ(r.anchor_ranges[0].anchor, "BS1");
  ASSERT_EQ(r.anchor_ranges[0].ranges.size(), 2u);
  EXPECT_EQ(r.anchor_ranges[0].ranges[1].anchor, "BS4");
  EXPECT_DOUBLE_EQ(r.anchor_ranges[0].ranges[1].d, 19.98);
}

TEST(AnchorRangesCodec, RejectsBadAnchorRangesNamingTheField) {
  const core::Site site = TestSite();
  DecodeContext context;
  context.site = &site;
  const std::pair<const char*, const char*> cases[] = {
      {R"({"type": "anchor_ranges", "t": 1, "ranges": [{"anchor": "BS2", "d": 1}]})",
       "[0].anchor: missing"},
      {R"({"type": "anchor_ranges", "anchor": "BS9", "t": 1, "ranges": [{"anchor": "BS2", "d": 1}]})",
       "[0].anchor: unknown anchor"},
      {R"({"type": "anchor_ranges", "anchor": "BS1", "ranges": [{"anchor": "BS2", "d": 1}]})",
       "[0].t: missing"},
      {R"({"type": "anchor_ranges", "anchor": "BS1", "t": 1, "ranges": []})",
       "[0].ranges: expected at least one"},
      {R"({"type": "anchor_ranges", "anchor": "BS1", "t": 1, "ranges": [{"anchor": "BS1", "d": 1}]})",
       "[0].ranges[0].anchor: an anchor's range to itself"},
      {R"({"type": "anchor_ranges", "anchor": "BS1", "t": 1, "ranges": [{"anchor": "BS2", "d": 1}, {"anchor": "BS2", "d": 2}]})",
       "[0].ranges[1].anchor: anchor \"BS2\" given twice"},
      {R"({"type": "anchor_ranges", "anchor": "BS1", "t": 1, "ranges": [{"anchor": "BS2", "d": 0}]})",
       "[0].ranges[0].d: expected a distance > 0"},
      {R"({"type": "anchor_ranges", "anchor": "BS1", "t": 1, "ranges": [{"anchor": "BS2", "d": "x"}]})",
       "[0].ranges[0].d: expected a finite number"},
      {R"({"type": "anchor_ranges", "anchor": "BS1", "t": 1, "ranges": [{"anchor": "BS2", "d": 5000}]})",
       "[0].ranges[0].d: expected a distance <="},
  };
  for (const auto& [body, want] : cases) {
    const DecodeResult r = DecodeReports(body, false, context);
    ASSERT_EQ(r.error, DecodeError::kNone) << body;
    EXPECT_TRUE(r.anchor_ranges.empty()) << body;
    ASSERT_EQ(r.rejected.size(), 1u) << body;
    EXPECT_EQ(r.rejected[0].error.rfind(want, 0), 0u)
        << r.rejected[0].error << " (wanted " << want << ")";
  }
}

TEST(AnchorRoutes, SurveyProposesTheMovedAnchorAndMovesNothing) {
  TestServer server(WithTokens());
  auto ingest = server.Client("ing");
  auto admin = server.Client("adm");
  // Before any anchor range: 409, naming what is missing.
  auto none = admin->Post("/api/v1/anchors/survey", "", "application/json");
  ASSERT_TRUE(none);
  EXPECT_EQ(none->status, 409);
  EXPECT_NE(none->body.find("anchor_ranges"), std::string::npos) << none->body;

  json body = json::array();
  for (int k = 0; k < 5; ++k) {
    for (int i = 0; i < 4; ++i) body.push_back(AnchorRanges(i, 1765600000.0 + k));
  }
  // A bad one among them is rejected by index, naming the field; the others are accepted.
  body.push_back({{"type", "anchor_ranges"},
                  {"anchor", "BS1"},
                  {"t", 1765600010.0},
                  {"ranges", {{{"anchor", "BS9"}, {"d", 3.0}}}}});
  auto posted = ingest->Post("/api/v1/reports", body.dump(), "application/json");
  ASSERT_TRUE(posted);
  ASSERT_EQ(posted->status, 202) << posted->body;
  const json reply = json::parse(posted->body);
  EXPECT_EQ(reply["accepted"], 20);
  ASSERT_EQ(reply["rejected"].size(), 1u);
  EXPECT_EQ(reply["rejected"][0]["index"], 20);
  EXPECT_NE(reply["rejected"][0]["error"].get<std::string>().find("ranges[0].anchor"),
            std::string::npos);

  // The survey needs the admin token.
  auto refused = ingest->Post("/api/v1/anchors/survey", "", "application/json");
  ASSERT_TRUE(refused);
  EXPECT_EQ(refused->status, 403);
  // No surveyed anchors in the test site: without a declared frame it says so.
  auto no_gauge = admin->Post("/api/v1/anchors/survey", "", "application/json");
  ASSERT_TRUE(no_gauge);
  EXPECT_EQ(no_gauge->status, 422);
  EXPECT_NE(no_gauge->body.find("gauge"), std::string::npos) << no_gauge->body;
  auto bad_key = admin->Post("/api/v1/anchors/survey", R"({"orign": "BS1"})", "application/json");
  ASSERT_TRUE(bad_key);
  EXPECT_EQ(bad_key->status, 400);
  EXPECT_NE(bad_key->body.find("orign"), std::string::npos);

  // Four anchors give six links: too few for four delays as well, so this site surveys without
  // them; one mounting height, so a height prior.
  auto res = admin->Post("/api/v1/anchors/survey",
                         R"({"origin": "BS1", "axis": "BS2", "plane": "BS4", "delays": false,
                             "height_prior_sigma": 0.05})",
                         "application/json");
  ASSERT_TRUE(res);
  ASSERT_EQ(res->status, 200) << res->body;
  const json survey = json::parse(res->body);
  EXPECT_EQ(survey["applied"], false);
  EXPECT_EQ(survey["ranges_used"], 60);
  ASSERT_EQ(survey["anchors"].size(), 4u);
  const json& bs3 = survey["anchors"][2];
  EXPECT_EQ(bs3["id"], "BS3");
  // Exact ranges: BS3 comes back to its true place; the change against the file is (-0.4, 0.3).
  EXPECT_NEAR(bs3["pos"][0].get<double>(), 19.6, 0.01);
  EXPECT_NEAR(bs3["pos"][1].get<double>(), 20.3, 0.01);
  EXPECT_NEAR(bs3["change"][0].get<double>(), -0.4, 0.01);
  EXPECT_NEAR(bs3["moved"].get<double>(), 0.5, 0.01);
  EXPECT_NEAR(survey["site"]["anchors"][2]["pos"][0].get<double>(), 19.6, 0.01);
  EXPECT_LT(survey["rms_after"].get<double>(), 0.005);
  EXPECT_GT(survey["rms_before"].get<double>(), 0.1);
  // Nothing moved.
  auto site = admin->Get("/api/v1/site");
  ASSERT_TRUE(site);
  EXPECT_EQ(json::parse(site->body)["anchors"][2]["pos"][0], 20.0);
}

TEST(AnchorRoutes, AnchorRangesSurviveARestart) {
  TempDir dir;
  const std::string db = dir.path() + "/rtls.db";
  {
    TestServer server(WithTokens(), db);
    json body = json::array();
    for (int i = 0; i < 4; ++i) body.push_back(AnchorRanges(i, 1765600000.0));
    auto posted = server.Client("ing")->Post("/api/v1/reports", body.dump(), "application/json");
    ASSERT_TRUE(posted);
    ASSERT_EQ(posted->status, 202);
    server.Stop();
  }
  TestServer again(WithTokens(), db);
  auto res = again.Client("adm")->Post(
      "/api/v1/anchors/survey",
      R"({"origin": "BS1", "axis": "BS2", "plane": "BS4", "delays": false})", "application/json");
  ASSERT_TRUE(res);
  ASSERT_EQ(res->status, 200) << res->body;
  EXPECT_EQ(json::parse(res->body)["ranges_used"], 12);
}

TEST(AnchorRoutes, AnchorsAnswerHealthAndMetricsAndAnnounceASilentAnchor) {
  Settings settings;
  settings.anchors.health.silent_after_s = 1.0;
  settings.anchors.evaluate_interval_s = 0.1;
  // The webhook: a small HTTP server of the test's that records what it is sent.
  httplib::Server hook;
  std::mutex mu;
  std::vector<std::string> hooked;
  hook.Post("/hook", [&](const httplib::Request& req, httplib::Response& res) {
    std::lock_guard<std::mutex> lock(mu);
    hooked.push_back(req.body);
    res.status = 204;
  });
  const int hook_port = hook.bind_to_any_port("127.0.0.1");
  std::thread hook_thread([&] { hook.listen_after_bind(); });
  settings.anchors.webhook_url = "http://127.0.0.1:" + std::to_string(hook_port) + "/hook";
  TestServer server(settings);
  WsClient live;
  ASSERT_TRUE(live.Connect(server.ws_port(), "/ws/live"));
  // agv-1 hears BS1-BS3, never BS4.
  auto client = server.Client();
  json r = RangesReport("agv-1", 1765600000.0, 5, 5);
  r["ranges"].erase(3);
  auto posted = client->Post("/api/v1/reports", r.dump(), "application/json");
  ASSERT_TRUE(posted);
  ASSERT_EQ(posted->status, 202) << posted->body;
  server.Settle();
  bool silent = false;
  for (int i = 0; i < 20 && !silent; ++i) {
    const auto event = live.ReadType("anchor");
    ASSERT_TRUE(event) << "no anchor event";
    silent = (*event)["anchor"] == "BS4" && (*event)["state"] == "silent";
  }
  EXPECT_TRUE(silent);
  auto anchors = client->Get("/api/v1/anchors");
  ASSERT_TRUE(anchors);
  ASSERT_EQ(anchors->status, 200);
  const json list = json::parse(anchors->body);
  ASSERT_EQ(list.size(), 4u);
  for (const char* key :
       {"state", "reports_per_s", "rejected_share", "residual_mean", "bias", "last_heard"}) {
    EXPECT_TRUE(list[0]["health"].contains(key)) << key;
  }
  EXPECT_EQ(list[3]["id"], "BS4");
  EXPECT_EQ(list[3]["health"]["state"], "silent");
  EXPECT_TRUE(list[3]["health"]["last_heard"].is_null());
  EXPECT_TRUE(list[0]["health"]["last_heard"].is_number());
  EXPECT_EQ(list[0]["pos"], json::array({0.0, 0.0, 3.0}));
  auto metrics = client->Get("/metrics");
  ASSERT_TRUE(metrics);
  EXPECT_NE(metrics->body.find("rtls_anchor_state{anchor=\"BS4\"} 1"), std::string::npos);
  EXPECT_NE(metrics->body.find("rtls_anchor_reports_per_second{anchor=\"BS1\"}"),
            std::string::npos);
  EXPECT_TRUE(Eventually([&] {
    std::lock_guard<std::mutex> lock(mu);
    for (const auto& b : hooked) {
      if (b.find("\"BS4\"") != std::string::npos && b.find("silent") != std::string::npos)
        return true;
    }
    return false;
  }));
  server.Stop();
  hook.stop();
  hook_thread.join();
}

// The online calibration with calibration.apply: BS2's ranges are 0.3 m long. GET /api/v1/anchors
// says BS2's health is judged on the calibrated ranges, and after a restart on the same file the
// learnt bias and its history are back and applied to the first fix at once.
TEST(AnchorRoutes, CalibrationIsJudgedSaysSoAndSurvivesARestart) {
  TempDir dir;
  const std::string db = dir.path() + "/rtls.db";
  Settings settings;
  settings.engine.calibration.apply = true;
  settings.engine.calibration.min_samples = 20;
  settings.engine.calibration.history_interval_s = 1.0;
  const double t0 = 1765600000.0;
  const auto biased = [](json r) {
    r["ranges"][1]["d"] = r["ranges"][1]["d"].get<double>() + 0.3;
    return r;
  };
  json before;
  {
    TestServer server(settings, db);
    json body = json::array();
    for (int i = 0; i < 60; ++i) body.push_back(biased(RangesReport("ref-1", t0 + 0.5 * i, 5, 5)));
    ASSERT_EQ(PostReports(server, body), 202);
    server.Settle();
    auto res = server.Client()->Get("/api/v1/anchors");
    ASSERT_TRUE(res);
    ASSERT_EQ(res->status, 200);
    before = json::parse(res->body);
    ASSERT_EQ(before.size(), 4u);
    const json& bs2 = before[1];
    EXPECT_EQ(bs2["id"], "BS2");
    EXPECT_NEAR(bs2["calibration"]["bias"].get<double>(), 0.3, 1e-3);
    EXPECT_TRUE(bs2["calibration"]["applied"].get<bool>());
    EXPECT_EQ(bs2["calibration"]["samples"], 60);
    EXPECT_GE(bs2["calibration"]["history"].size(), 25u);
    EXPECT_EQ(bs2["health"]["judged"], "calibrated");
    EXPECT_NEAR(bs2["health"]["bias_raw"].get<double>(), 0.3, 1e-3);
    // Its judged bias: the 19 reference ranges before the calibration applied are raw (0.3 m),
    // the other 41 calibrated (0 m).
    EXPECT_NEAR(bs2["health"]["bias"].get<double>(), 0.3 * 19.0 / 60.0, 0.01);
    server.Stop();
  }
  TestServer again(settings, db);
  auto res = again.Client()->Get("/api/v1/anchors");
  ASSERT_TRUE(res);
  const json after = json::parse(res->body);
  for (std::size_t j = 0; j < 4; ++j) {
    const json &b = before[j]["calibration"], &a = after[j]["calibration"];
    EXPECT_EQ(a["bias"], b["bias"]) << j;
    EXPECT_EQ(a["sigma"], b["sigma"]) << j;
    EXPECT_EQ(a["samples"], b["samples"]) << j;
    EXPECT_EQ(a["applied"], b["applied"]) << j;
    EXPECT_EQ(a["history"], b["history"]) << j;
  }
  // A tag's first fix after the restart has BS2's 0.3 m taken out (without: about 0.3 m off).
  ASSERT_EQ(PostReports(again, biased(RangesReport("agv-1", t0 + 100.0, 12, 8))), 202);
  again.Settle();
  auto tag = again.Client()->Get("/api/v1/tags/agv-1");
  ASSERT_TRUE(tag);
  ASSERT_EQ(tag->status, 200) << tag->body;
  const json fix = json::parse(tag->body)["last"];
  EXPECT_NEAR(fix["x"].get<double>(), 12.0, 0.03) << tag->body;
  EXPECT_NEAR(fix["y"].get<double>(), 8.0, 0.03) << tag->body;
  EXPECT_EQ(fix["anchors"], 4) << tag->body;  // BS2 used, not rejected as 10 sigma long
  EXPECT_TRUE(fix["rejected"].empty()) << tag->body;
}

}  // namespace
}  // namespace rtls::server::testing
