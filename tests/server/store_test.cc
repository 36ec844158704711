// The server on either store (--store, CONTRACT.md section 0): the same reports POSTed to a server
// on SQLite and to one on PostgreSQL give the same tracks over REST and the same export, and a
// restart on PostgreSQL keeps the positions. PostgreSQL is the test's own
// (tests/db/pg_test_util.h); the tests skip with the reason when its binaries are absent.
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "db/pg_test_util.h"
#include "test_harness.h"

namespace rtls::server {
namespace {

using nlohmann::json;
using testing::RangesReport;
using testing::TestServer;

constexpr double kT0 = 1765600000.0;

json Get(httplib::Client& client, const std::string& path) {
  const httplib::Result r = client.Get(path.c_str());
  EXPECT_TRUE(r) << path;
  if (!r) return json();
  EXPECT_EQ(r->status, 200) << path << ": " << r->body;
  return json::parse(r->body, nullptr, false);
}

std::string Body(httplib::Client& client, const std::string& path) {
  const httplib::Result r = client.Get(path.c_str());
  return r && r->status == 200 ? r->body : std::string("failed: ") + path;
}

// Two tags driving circles, 10 Hz for 20 s, posted in bodies of 50 reports.
void PostReports(httplib::Client& client) {
  json body = json::array();
  for (int i = 0; i < 200; ++i) {
    const double a = 0.05 * i;
    body.push_back(
        RangesReport("agv-1", kT0 + 0.1 * i, 10 + 5 * std::cos(a), 10 + 5 * std::sin(a)));
    body.push_back(RangesReport("pallet-1", kT0 + 0.1 * i, 4 + 0.01 * i, 15));
    if (body.size() == 50) {
      const httplib::Result r = client.Post("/api/v1/reports", body.dump(), "application/json");
      ASSERT_TRUE(r);
      ASSERT_EQ(r->status, 202) << r->body;
      body = json::array();
    }
  }
}

TEST(ServerStore, TheSameReportsGiveTheSameTracksAndExportOnSqliteAndPostgresql) {
  db::testing::PgServer& pg = db::testing::PgServer::Shared();
  if (!pg.ok()) GTEST_SKIP() << pg.why();
  const std::string uri = pg.NewDatabase();
  ASSERT_FALSE(uri.empty()) << pg.why();
  TestServer sqlite;
  TestServer postgres(Settings{}, uri);
  auto a = sqlite.Client();
  auto b = postgres.Client();
  PostReports(*a);
  PostReports(*b);
  sqlite.Settle();
  postgres.Settle();

  for (const char* tag : {"agv-1", "pallet-1"}) {
    const std::string path = std::string("/api/v1/tags/") + tag + "/track?limit=10000";
    const json ta = Get(*a, path), tb = Get(*b, path);
    ASSERT_EQ(ta.at("points").size(), tb.at("points").size()) << tag;
    EXPECT_GT(ta.at("points").size(), 150u) << tag;  // ~1 fix a report after the first epochs
    for (std::size_t i = 0; i < ta.at("points").size(); ++i) {
      const json& p = ta.at("points")[i];
      const json& q = tb.at("points")[i];
      EXPECT_EQ(p.at("t"), q.at("t"));
      const double d = std::hypot(p.at("x").get<double>() - q.at("x").get<double>(),
                                  p.at("y").get<double>() - q.at("y").get<double>());
      EXPECT_LE(d, 0.001) << tag << " at " << p.at("t");
    }
  }
  EXPECT_EQ(Body(*a, "/api/v1/export?format=ndjson"), Body(*b, "/api/v1/export?format=ndjson"));
  EXPECT_EQ(Body(*a, "/api/v1/export?format=csv"), Body(*b, "/api/v1/export?format=csv"));

  // A restart on the same database: the positions come back from the store's latest fixes.
  const json before = Get(*b, "/api/v1/positions");
  postgres.Stop();
  TestServer again(Settings{}, uri);
  const json after = Get(*again.Client(), "/api/v1/positions");
  ASSERT_EQ(before.size(), 2u);
  ASSERT_EQ(after.size(), before.size());
  for (std::size_t i = 0; i < before.size(); ++i) EXPECT_EQ(after[i].at("t"), before[i].at("t"));
}

TEST(ServerStore, AnUnreachablePostgresqlIsAStartErrorNamingTheStoreWithoutItsPassword) {
  Server server;
  ServerOptions options;
  options.site = testing::TestSite();
  options.db_path = "postgresql://rtls:secret@127.0.0.1:1/none?connect_timeout=2";
  options.http_port = 0;
  options.ws_port = 0;
  options.quiet = true;
  const core::Status status = server.Start(options);
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find("--store postgresql://rtls:***@127.0.0.1:1"), std::string::npos)
      << status.message();
  EXPECT_EQ(status.message().find("secret"), std::string::npos) << status.message();
}

}  // namespace
}  // namespace rtls::server
