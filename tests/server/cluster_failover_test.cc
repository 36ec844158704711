// Shard leases and failover (server/bus_node.h, docs/cluster.md): two engine nodes share the
// shards through leases in the NATS KV; one is killed (kill -9) or stalled (SIGSTOP) under a
// steady report stream, the other takes its shards, and every report answered 202 ends up in
// PostgreSQL exactly once. The built rtls-server as separate processes on a nats-server and a
// PostgreSQL the test starts; skips with the reason where either is absent. The times printed
// are figures of one run on whatever machine runs it, not asserted.
#include <signal.h>

#include <atomic>
#include <cmath>
#include <fstream>
#include <mutex>
#include <set>
#include <thread>

#include "bus/bus.h"
#include "bus/nats_test_util.h"
#include "db/pg.h"
#include "db/pg_test_util.h"
#include "server/server_process.h"
#include "server/test_harness.h"  // first: it orders Eigen before httplib

namespace rtls::server::testing {
namespace {

using bus::testing::NatsServer;
using db::testing::PgServer;
using Clock = std::chrono::steady_clock;

constexpr int kShards = 4;
constexpr int kTags = 12;

double WallNow() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

std::string WriteFile(const std::string& path, const std::string& text) {
  std::ofstream(path) << text;
  return path;
}

std::string Tag(int k) { return "agv-" + std::to_string(k + 1); }

// A (tag, t) key to the millisecond: reports are 100 ms apart per tag.
using Key = std::pair<std::string, long long>;
Key KeyOf(const std::string& tag, double t) { return {tag, std::llround(t * 1000.0)}; }

nlohmann::json Health(const ServerProcess& p) {
  auto r = p.Client()->Get("/healthz");
  if (!r) return nlohmann::json();
  const nlohmann::json h = nlohmann::json::parse(r->body, nullptr, false);
  return h.is_object() && h.contains("node") ? h["node"] : nlohmann::json();
}

std::size_t ShardCount(const ServerProcess& p) {
  const nlohmann::json n = Health(p);
  return n.is_object() && n["shards"].is_array() ? n["shards"].size() : 0;
}

// Posts a body of one report of every tag each 50 ms (tags on circles, 10 Hz of measurement time
// per tag, 240 reports/s) to the ingest node until stopped; remembers every report of a body
// answered 202.
class Stream {
 public:
  explicit Stream(const ServerProcess& ingest) : client_(ingest.Client()) {
    thread_ = std::thread([this] { Run(); });
  }
  ~Stream() { Stop(); }
  void Stop() {
    stop_.store(true);
    if (thread_.joinable()) thread_.join();
  }
  std::set<Key> accepted() {
    std::lock_guard<std::mutex> lock(mu_);
    return accepted_;
  }
  int refused() const { return refused_.load(); }
  int bodies() const { return bodies_.load(); }

 private:
  void Run() {
    const double t0 = WallNow() - 60.0;
    for (int i = 0; !stop_.load(); ++i) {
      nlohmann::json body = nlohmann::json::array();
      std::vector<Key> keys;
      for (int k = 0; k < kTags; ++k) {
        const double a = 0.05 * i + 0.5 * k;
        const double t = t0 + 0.1 * i;
        body.push_back(RangesReport(Tag(k), t, 10 + 6 * std::cos(a), 10 + 6 * std::sin(a)));
        keys.push_back(KeyOf(Tag(k), t));
      }
      auto r = client_->Post("/api/v1/reports", body.dump(), "application/json");
      if (r && r->status == 202) {
        const nlohmann::json answer = nlohmann::json::parse(r->body, nullptr, false);
        if (answer.is_object() && answer.value("accepted", 0) == kTags) {
          std::lock_guard<std::mutex> lock(mu_);
          accepted_.insert(keys.begin(), keys.end());
        }
        bodies_.fetch_add(1);
      } else {
        refused_.fetch_add(1);  // not 202: the reports are the client's to send again
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }

  std::unique_ptr<httplib::Client> client_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  std::atomic<int> refused_{0};
  std::atomic<int> bodies_{0};
  std::mutex mu_;
  std::set<Key> accepted_;
};

// Every fix of the store's SQL view as (tag, t) keys, and the count of rows.
std::multiset<Key> StoredKeys(const std::string& uri) {
  db::pg::Connection c(uri);
  const db::pg::Result r = c.Exec("SELECT tag, t FROM fixes", "fixes");
  std::multiset<Key> out;
  for (int i = 0; i < r.rows(); ++i) out.insert(KeyOf(std::string(r.Text(i, 0)), r.Double(i, 1)));
  return out;
}

// Waits until the store holds every accepted report's fix (or 90 s pass), then checks each is
// there exactly once and nothing else is.
void ExpectEachStoredOnce(const std::string& uri, const std::set<Key>& accepted) {
  std::multiset<Key> stored;
  const auto start = Clock::now();
  Eventually(
      [&] {
        try {
          stored = StoredKeys(uri);
        } catch (const std::exception&) {
          return false;
        }
        std::size_t found = 0;
        for (const Key& k : accepted) found += stored.count(k) > 0 ? 1 : 0;
        return found == accepted.size();
      },
      std::chrono::milliseconds(90000));
  std::printf("figures: %zu accepted reports all in PostgreSQL %.2f s after the stream ended\n",
              accepted.size(), Seconds(start, Clock::now()));
  std::size_t missing = 0, twice = 0, extra = 0;
  for (const Key& k : accepted) {
    const std::size_t n = stored.count(k);
    if (n == 0) ++missing;
    if (n > 1) ++twice;
  }
  for (const Key& k : stored) extra += accepted.count(k) == 0 ? 1 : 0;
  EXPECT_EQ(missing, 0u) << "accepted reports without a stored fix";
  EXPECT_EQ(twice, 0u) << "reports stored more than once";
  EXPECT_EQ(extra, 0u) << "stored fixes of no accepted report";
  EXPECT_EQ(stored.size(), accepted.size());
}

struct Cluster {
  NatsServer nats;
  std::string store;
  std::string skip;
  TempDir dir;
  std::string site, config;
  std::unique_ptr<ServerProcess> a, b, ingest;

  Cluster() {
    if (kServerBinary == nullptr) {
      skip = "RTLS_SERVER_BINARY not set";
      return;
    }
    if (!nats.ok()) {
      skip = nats.why();
      return;
    }
    PgServer& pg = PgServer::Shared();
    if (!pg.ok()) {
      skip = pg.why();
      return;
    }
    store = pg.NewDatabase();
    if (store.empty()) {
      skip = pg.why();
      return;
    }
    site = WriteFile(dir.path() + "/site.json", kSiteJson);
    config = WriteFile(dir.path() + "/server.json",
                       R"({"http": {"bind": "127.0.0.1"}, "web_root": ")" + dir.path() +
                           R"(/none", "bus": {"shards": 4, "lease_ttl_s": 3}})");
  }
  std::unique_ptr<ServerProcess> Node(const char* role) {
    ChildOptions options;
    options.args = {"--bus", nats.url(), "--role", role, "--config", config};
    return std::make_unique<ServerProcess>(site, store, options);
  }
  // Two engines and an ingest node, the shards shared out two and two.
  void Start() {
    a = Node("engine");
    ASSERT_GT(a->port(), 0) << a->startup_output();
    ASSERT_TRUE(Eventually([&] { return ShardCount(*a) == kShards; }, std::chrono::seconds(30)))
        << Health(*a).dump();
    b = Node("engine");
    ASSERT_GT(b->port(), 0) << b->startup_output();
    ingest = Node("ingest");
    ASSERT_GT(ingest->port(), 0) << ingest->startup_output();
    const auto start = Clock::now();
    ASSERT_TRUE(Eventually([&] { return ShardCount(*a) == 2 && ShardCount(*b) == 2; },
                           std::chrono::seconds(30)))
        << Health(*a).dump() << "\n"
        << Health(*b).dump();
    std::printf("figures: a second engine got its half of the shards in %.2f s\n",
                Seconds(start, Clock::now()));
  }
};

TEST(ClusterFailover, EveryShardHasTagsOfTheStream) {
  // The failover tests below need each of the 4 shards to carry some of the 12 tags.
  std::set<int> shards;
  for (int k = 0; k < kTags; ++k) shards.insert(bus::ShardOf(Tag(k), kShards));
  EXPECT_EQ(shards.size(), static_cast<std::size_t>(kShards));
}

TEST(ClusterFailover, AKilledEnginesShardsAreTakenOverAndEveryAcceptedReportIsStoredOnce) {
  Cluster c;
  if (!c.skip.empty()) GTEST_SKIP() << c.skip;
  c.Start();
  if (HasFatalFailure()) return;
  const std::string dead_id = Health(*c.a)["id"];
  const nlohmann::json dead_shards = Health(*c.a)["shards"];

  Stream stream(*c.ingest);
  std::this_thread::sleep_for(std::chrono::seconds(3));
  const int before = stream.bodies();
  const double killed_wall = WallNow();
  c.a->Kill(SIGKILL);
  const auto killed = Clock::now();
  ASSERT_TRUE(Eventually([&] { return ShardCount(*c.b) == kShards; }, std::chrono::seconds(60)))
      << Health(*c.b).dump();
  const double takeover_s = Seconds(killed, Clock::now());
  std::this_thread::sleep_for(std::chrono::seconds(3));
  stream.Stop();
  std::printf(
      "figures: kill -9 of one of two engines under a stream of 12 reports a body, a body each "
      "50 ms: the survivor owned all %d shards %.2f s later (lease TTL 3 s); %d bodies before "
      "the kill, %d in all, %d not answered 202\n",
      kShards, takeover_s, before, stream.bodies(), stream.refused());
  EXPECT_GT(stream.bodies(), before);

  // The survivor's /healthz: every shard, the two it took after the kill taken from the dead
  // node, named so (the two it got at the start came from it too: given up for balance).
  const nlohmann::json h = Health(*c.b);
  EXPECT_TRUE(h["lost"].empty()) << h.dump();
  EXPECT_EQ(h["engines"], 1) << h.dump();
  std::set<int> from_dead;
  for (const auto& t : h["taken"]) {
    if (t["at"].get<double>() < killed_wall) continue;
    EXPECT_EQ(t["from"], dead_id) << h.dump();
    from_dead.insert(t["shard"].get<int>());
  }
  std::set<int> expected_from_dead;
  for (const auto& k : dead_shards) expected_from_dead.insert(k.get<int>());
  EXPECT_EQ(from_dead, expected_from_dead) << h.dump();
  const auto metrics = c.b->Client()->Get("/metrics");
  ASSERT_TRUE(metrics);
  for (const char* name : {"rtls_bus_consumer_resets_total", "rtls_bus_tags_resumed_total"}) {
    const std::size_t at = metrics->body.find(std::string("\n") + name + " ");
    if (at != std::string::npos) {
      std::printf("figures: survivor %s\n",
                  metrics->body.substr(at + 1, metrics->body.find('\n', at + 1) - at - 1).c_str());
    }
  }
  ExpectEachStoredOnce(c.store, stream.accepted());
}

TEST(ClusterFailover, AStalledEngineLosesItsLeasesStopsConsumingAndGetsItsShareBack) {
  Cluster c;
  if (!c.skip.empty()) GTEST_SKIP() << c.skip;
  c.Start();
  if (HasFatalFailure()) return;
  Stream stream(*c.ingest);
  std::this_thread::sleep_for(std::chrono::seconds(2));
  // SIGSTOP: the process holds its leases but renews nothing; the other takes its shards.
  ASSERT_EQ(kill(c.a->pid(), SIGSTOP), 0);
  const auto stalled = Clock::now();
  ASSERT_TRUE(Eventually([&] { return ShardCount(*c.b) == kShards; }, std::chrono::seconds(60)))
      << Health(*c.b).dump();
  std::printf("figures: the other engine owned all %d shards %.2f s after a SIGSTOP\n", kShards,
              Seconds(stalled, Clock::now()));
  std::this_thread::sleep_for(std::chrono::seconds(1));
  ASSERT_EQ(kill(c.a->pid(), SIGCONT), 0);
  // Woken, it finds its leases taken, says so, and stops consuming those shards; then the two
  // share the shards out again.
  nlohmann::json ha;
  ASSERT_TRUE(Eventually(
      [&] {
        ha = Health(*c.a);
        return ha.is_object() && !ha["lost"].empty();
      },
      std::chrono::seconds(30)))
      << ha.dump();
  bool named = false;
  for (const auto& l : ha["lost"]) {
    named = named || l.get<std::string>().find("lease taken by") != std::string::npos ||
            l.get<std::string>().find("not renewed") != std::string::npos;
  }
  EXPECT_TRUE(named) << ha.dump();
  ASSERT_TRUE(Eventually([&] { return ShardCount(*c.a) == 2 && ShardCount(*c.b) == 2; },
                         std::chrono::seconds(60)))
      << Health(*c.a).dump() << "\n"
      << Health(*c.b).dump();
  std::this_thread::sleep_for(std::chrono::seconds(2));
  stream.Stop();
  ExpectEachStoredOnce(c.store, stream.accepted());
}

}  // namespace
}  // namespace rtls::server::testing
