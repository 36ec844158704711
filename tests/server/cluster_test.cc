// Several server nodes on one NATS JetStream and one PostgreSQL store (server/bus_node.h,
// docs/cluster.md): the built rtls-server as separate ingest, engine and api processes, against
// the single in-process server on SQLite fed the same reports. Skips with the reason where
// nats-server or PostgreSQL is absent.
#include <fstream>
#include <map>
#include <random>

#include "bus/nats_test_util.h"
#include "db/pg_test_util.h"
#include "server/server_process.h"
#include "server/test_harness.h"  // first: it orders Eigen before httplib

namespace rtls::server::testing {
namespace {

using bus::testing::NatsServer;
using db::testing::PgServer;

double WallNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// Bodies of `ranges` reports of three tags moving on circles, ranges with 3 cm Gaussian noise
// (seed 15), 20 reports a body, the tags interleaved.
std::vector<std::string> Bodies(double t0, int epochs) {
  std::mt19937 rng(15);
  std::normal_distribution<double> noise(0.0, 0.03);
  const std::vector<std::string> tags = {"agv-1", "agv-2", "person-3"};
  std::vector<std::string> bodies;
  nlohmann::json body = nlohmann::json::array();
  for (int i = 0; i < epochs; ++i) {
    for (std::size_t k = 0; k < tags.size(); ++k) {
      const double a = 0.05 * i + 2.0 * static_cast<double>(k);
      nlohmann::json r =
          RangesReport(tags[k], t0 + 0.1 * i, 10 + 6 * std::cos(a), 10 + 6 * std::sin(a));
      for (auto& range : r["ranges"]) range["d"] = range["d"].get<double>() + noise(rng);
      body.push_back(std::move(r));
      if (body.size() == 20) {
        bodies.push_back(body.dump());
        body = nlohmann::json::array();
      }
    }
  }
  if (!body.empty()) bodies.push_back(body.dump());
  return bodies;
}

nlohmann::json Track(httplib::Client& client, const std::string& tag) {
  auto r = client.Get("/api/v1/tags/" + tag + "/track?limit=100000");
  if (!r || r->status != 200) return nlohmann::json::array();
  return nlohmann::json::parse(r->body)["points"];
}

std::string WriteFile(const std::string& path, const std::string& text) {
  std::ofstream(path) << text;
  return path;
}

TEST(Cluster, IngestEngineAndApiProcessesGiveTheSingleServersTracksWithinAMillimetre) {
  if (kServerBinary == nullptr) GTEST_SKIP() << "RTLS_SERVER_BINARY not set";
  NatsServer nats;
  if (!nats.ok()) GTEST_SKIP() << nats.why();
  PgServer& pg = PgServer::Shared();
  if (!pg.ok()) GTEST_SKIP() << pg.why();
  const std::string store = pg.NewDatabase();
  ASSERT_FALSE(store.empty()) << pg.why();

  TempDir dir;
  const std::string site = WriteFile(dir.path() + "/site.json", kSiteJson);
  const std::string config =
      WriteFile(dir.path() + "/server.json", R"({"http": {"bind": "127.0.0.1"}, "web_root": ")" +
                                                 dir.path() + R"(/none", "bus": {"shards": 4}})");
  const std::vector<std::string> bodies = Bodies(WallNow() - 120.0, 200);

  // The single server, in-process, on SQLite. The wall times printed are figures of this run (a
  // shared, loaded 2-core machine), not asserted.
  using Clock = std::chrono::steady_clock;
  auto seconds = [](Clock::time_point a, Clock::time_point b) {
    return std::chrono::duration<double>(b - a).count();
  };
  TestServer single;
  const auto single_start = Clock::now();
  {
    auto client = single.Client();
    for (const std::string& b : bodies) {
      auto r = client->Post("/api/v1/reports", b, "application/json");
      ASSERT_TRUE(r);
      ASSERT_EQ(r->status, 202) << r->body;
    }
    single.Settle();
  }
  const double single_s = seconds(single_start, Clock::now());

  // The cluster: three processes, one bus, one store.
  auto node = [&](const char* role) {
    ChildOptions options;
    options.args = {"--bus", nats.url(), "--role", role, "--config", config};
    return std::make_unique<ServerProcess>(site, store, options);
  };
  auto engine = node("engine");
  auto api = node("api");
  auto ingest = node("ingest");
  ASSERT_GT(engine->port(), 0) << engine->startup_output();
  ASSERT_GT(api->port(), 0) << api->startup_output();
  ASSERT_GT(ingest->port(), 0) << ingest->startup_output();
  const auto cluster_start = Clock::now();
  {
    auto client = ingest->Client();
    for (const std::string& b : bodies) {
      auto r = client->Post("/api/v1/reports", b, "application/json");
      ASSERT_TRUE(r);
      ASSERT_EQ(r->status, 202) << r->body;
      EXPECT_EQ(nlohmann::json::parse(r->body)["accepted"], nlohmann::json::parse(b).size());
    }
  }

  auto single_client = single.Client();
  auto api_client = api->Client();
  std::size_t compared = 0;
  for (const std::string tag : {"agv-1", "agv-2", "person-3"}) {
    const nlohmann::json expected = Track(*single_client, tag);
    ASSERT_GT(expected.size(), 150u) << tag;
    nlohmann::json got;
    // The engine commits, then the api node reads the store: wait for the whole track.
    ASSERT_TRUE(Eventually(
        [&] {
          got = Track(*api_client, tag);
          return got.size() >= expected.size();
        },
        std::chrono::milliseconds(60000)))
        << tag << ": " << got.size() << " of " << expected.size() << " fixes";
    ASSERT_EQ(got.size(), expected.size()) << tag;
    for (std::size_t i = 0; i < got.size(); ++i) {
      const nlohmann::json& a = expected[i];
      const nlohmann::json& b = got[i];
      ASSERT_EQ(a["t"].get<double>(), b["t"].get<double>()) << tag << " fix " << i;
      EXPECT_NEAR(a["x"].get<double>(), b["x"].get<double>(), 0.001) << tag << " fix " << i;
      EXPECT_NEAR(a["y"].get<double>(), b["y"].get<double>(), 0.001) << tag << " fix " << i;
      EXPECT_NEAR(a["z"].get<double>(), b["z"].get<double>(), 0.001) << tag << " fix " << i;
      EXPECT_EQ(a["anchors"], b["anchors"]) << tag << " fix " << i;
      ++compared;
    }
  }
  EXPECT_GT(compared, 450u);
  std::printf(
      "figures: %zu reports in %zu bodies; single server (SQLite): posted and committed in "
      "%.3f s; cluster (ingest, engine, api; PostgreSQL): posted (each 202 after the "
      "JetStream ack) and every fix readable on the api node in %.3f s\n",
      compared, bodies.size(), single_s, seconds(cluster_start, Clock::now()));

  // /positions on the api node comes from the fix subject: every tag's latest fix, as the
  // single server has it.
  auto single_positions = nlohmann::json::parse(single_client->Get("/api/v1/positions")->body);
  nlohmann::json api_positions;
  ASSERT_TRUE(Eventually([&] {
    auto r = api_client->Get("/api/v1/positions");
    if (!r || r->status != 200) return false;
    api_positions = nlohmann::json::parse(r->body);
    return api_positions.size() == single_positions.size() &&
           api_positions[0]["t"] == single_positions[0]["t"];
  }));
  for (std::size_t i = 0; i < api_positions.size(); ++i) {
    EXPECT_EQ(api_positions[i]["tag"], single_positions[i]["tag"]);
    EXPECT_NEAR(api_positions[i]["x"].get<double>(), single_positions[i]["x"].get<double>(), 0.001);
  }

  // Export (ndjson) from the api node has every fix of the single server's, in the same order.
  auto export_single = single_client->Get("/api/v1/export?format=ndjson");
  auto export_api = api_client->Get("/api/v1/export?format=ndjson");
  ASSERT_TRUE(export_single && export_api);
  ASSERT_EQ(export_api->status, 200);
  std::istringstream sa(export_single->body), sb(export_api->body);
  std::string la, lb;
  std::size_t lines = 0;
  while (std::getline(sa, la)) {
    ASSERT_TRUE(static_cast<bool>(std::getline(sb, lb))) << "export ends after " << lines;
    const auto fa = nlohmann::json::parse(la);
    const auto fb = nlohmann::json::parse(lb);
    ASSERT_EQ(fa["tag"], fb["tag"]);
    ASSERT_EQ(fa["t"], fb["t"]);
    EXPECT_NEAR(fa["x"].get<double>(), fb["x"].get<double>(), 0.001);
    ++lines;
  }
  EXPECT_FALSE(static_cast<bool>(std::getline(sb, lb))) << "the cluster exports more fixes";
  EXPECT_EQ(lines, compared);

  // Every role answers /healthz with its role; the engine runs all 4 shards and lost none.
  for (auto* p : {ingest.get(), engine.get(), api.get()}) {
    auto r = p->Client()->Get("/healthz");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200) << r->body;
    const auto h = nlohmann::json::parse(r->body);
    EXPECT_TRUE(h["node"]["bus"]["connected"].get<bool>()) << r->body;
    EXPECT_TRUE(h["node"]["lost"].empty()) << r->body;
  }
  const auto eh = nlohmann::json::parse(engine->Client()->Get("/healthz")->body);
  EXPECT_EQ(eh["node"]["role"], "engine");
  EXPECT_EQ(eh["node"]["shards"].size(), 4u);
}

TEST(Cluster, ARoleOtherThanAllNeedsABus) {
  if (kServerBinary == nullptr) GTEST_SKIP() << "RTLS_SERVER_BINARY not set";
  TempDir dir;
  const std::string site = WriteFile(dir.path() + "/site.json", kSiteJson);
  ChildOptions options;
  options.args = {"--role", "engine"};
  ServerProcess p(site, dir.path() + "/rtls.db", options);
  const int status = p.Wait();
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 2) << p.startup_output();
  EXPECT_NE(p.startup_output().find("--role engine: needs --bus"), std::string::npos)
      << p.startup_output();
}

TEST(Cluster, AnIngestNodeWithoutItsBusAnswers503AndNamesIt) {
  if (kServerBinary == nullptr) GTEST_SKIP() << "RTLS_SERVER_BINARY not set";
  NatsServer nats;
  if (!nats.ok()) GTEST_SKIP() << nats.why();
  TempDir dir;
  const std::string site = WriteFile(dir.path() + "/site.json", kSiteJson);
  ChildOptions options;
  options.args = {"--bus", nats.url(), "--role", "ingest"};
  ServerProcess ingest(site, dir.path() + "/rtls.db", options);
  ASSERT_GT(ingest.port(), 0) << ingest.startup_output();
  auto client = ingest.Client();
  const std::string body = RangesReport("agv-1", WallNow(), 5, 5).dump();
  auto ok = client->Post("/api/v1/reports", body, "application/json");
  ASSERT_TRUE(ok);
  EXPECT_EQ(ok->status, 202) << ok->body;
  nats.Kill();  // the only NATS server is gone: nothing can be acked
  auto refused = client->Post("/api/v1/reports", body, "application/json");
  ASSERT_TRUE(refused);
  EXPECT_EQ(refused->status, 503) << refused->body;
  EXPECT_NE(refused->body.find("bus"), std::string::npos) << refused->body;
  auto health = client->Get("/healthz");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 503) << health->body;
  EXPECT_NE(health->body.find("not connected"), std::string::npos) << health->body;
}

}  // namespace
}  // namespace rtls::server::testing
