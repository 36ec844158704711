// MQTT ingest (CONTRACT.md section 9) through the nats-server's MQTT listener: Debian's
// mosquitto_pub publishes bodies at QoS 1 to rtls/<site>/reports, and a --bus node stores their
// fixes (server/bus_node.h). Skips where nats-server or mosquitto_pub is absent.
#include <fstream>

#include "bus/nats_test_util.h"
#include "server/server_process.h"
#include "server/test_harness.h"  // first: it orders Eigen before httplib

namespace rtls::server::testing {
namespace {

using bus::testing::NatsServer;

double WallNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

// mosquitto_pub at QoS 1 (it returns once the broker's PUBACK came): its exit status.
int MosquittoPub(int port, const std::string& topic, const std::string& file) {
  const std::string cmd = "mosquitto_pub -h 127.0.0.1 -p " + std::to_string(port) +
                          " -q 1 -i rtls-test-gateway -t " + topic + " -f " + file + " 2>&1";
  return std::system(cmd.c_str());
}

std::size_t TrackSize(httplib::Client& client, const std::string& tag) {
  auto r = client.Get("/api/v1/tags/" + tag + "/track?limit=100000");
  if (!r || r->status != 200) return 0;
  return nlohmann::json::parse(r->body)["points"].size();
}

double Metric(httplib::Client& client, const std::string& name) {
  auto r = client.Get("/metrics");
  if (!r || r->status != 200) return -1;
  const std::size_t at = r->body.find("\n" + name + " ");
  if (at == std::string::npos) return -1;
  return std::atof(r->body.c_str() + at + name.size() + 2);
}

TEST(MqttIngest, QoS1BodiesAreStoredAndTheirBadReportsCounted) {
  if (kServerBinary == nullptr) GTEST_SKIP() << "RTLS_SERVER_BINARY not set";
  if (std::system("command -v mosquitto_pub >/dev/null 2>&1") != 0) {
    GTEST_SKIP() << "mosquitto_pub is not installed (Debian package mosquitto-clients)";
  }
  NatsServer nats(/*mqtt=*/true);
  if (!nats.ok()) GTEST_SKIP() << nats.why();
  ASSERT_GT(nats.mqtt_port(), 0);
  TempDir dir;
  const std::string site = dir.path() + "/site.json";
  std::ofstream(site) << kSiteJson;
  const std::string config = dir.path() + "/server.json";
  std::ofstream(config) << R"({"http": {"bind": "127.0.0.1"}, "bus": {"shards": 2}})";
  ChildOptions options;
  options.args = {"--bus", nats.url(), "--role", "all", "--config", config};
  ServerProcess node(site, dir.path() + "/rtls.db", options);
  ASSERT_GT(node.port(), 0) << node.startup_output();

  // An array body of agv-1 (10 reports and one naming an anchor the site lacks), and an NDJSON
  // body of agv-2 (10 reports).
  const double t0 = WallNow() - 60.0;
  nlohmann::json array = nlohmann::json::array();
  for (int i = 0; i < 10; ++i) array.push_back(RangesReport("agv-1", t0 + 0.1 * i, 5 + 0.1 * i, 5));
  nlohmann::json bad = RangesReport("agv-1", t0 + 5.0, 5, 5);
  bad["ranges"][0]["anchor"] = "NOPE";
  array.push_back(bad);
  std::string ndjson;
  for (int i = 0; i < 10; ++i)
    ndjson += RangesReport("agv-2", t0 + 0.1 * i, 15, 5 + 0.1 * i).dump() + "\n";
  std::ofstream(dir.path() + "/a.json") << array.dump();
  std::ofstream(dir.path() + "/b.ndjson") << ndjson;
  const std::string topic = "rtls/test-site/reports";
  ASSERT_EQ(MosquittoPub(nats.mqtt_port(), topic, dir.path() + "/a.json"), 0);
  ASSERT_EQ(MosquittoPub(nats.mqtt_port(), topic, dir.path() + "/b.ndjson"), 0);

  auto client = node.Client();
  ASSERT_TRUE(Eventually(
      [&] { return TrackSize(*client, "agv-1") == 10 && TrackSize(*client, "agv-2") == 10; },
      std::chrono::milliseconds(60000)))
      << "agv-1 " << TrackSize(*client, "agv-1") << ", agv-2 " << TrackSize(*client, "agv-2");
  ASSERT_TRUE(Eventually([&] { return Metric(*client, "rtls_mqtt_bodies_total") == 2; }));
  EXPECT_EQ(Metric(*client, "rtls_mqtt_reports_rejected_total"), 1);
  EXPECT_EQ(Metric(*client, "rtls_mqtt_bodies_refused_total"), 0);
}

}  // namespace
}  // namespace rtls::server::testing
