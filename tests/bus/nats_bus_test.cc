// bus/bus.h against a real nats-server on loopback (tests/bus/nats_test_util.h).
#include <gtest/gtest.h>

#include <chrono>
#include <condition_variable>
#include <mutex>
#include <set>
#include <thread>

#include "bus/bus.h"
#include "bus/nats_test_util.h"  // tests/bus/

namespace rtls::bus {
namespace {

using testing::NatsServer;

std::unique_ptr<Bus> ConnectTo(const NatsServer& nats) {
  std::unique_ptr<Bus> bus;
  const core::Status s = Bus::Connect(nats.url(), BusOptions{}, &bus);
  EXPECT_TRUE(s.ok()) << s.message();
  return bus;
}

TEST(BusUri, AcceptsAListOfServersWithOrWithoutTheSchemeRepeated) {
  std::vector<std::string> servers;
  std::string why;
  ASSERT_TRUE(ParseBusUri("nats://a:4222,nats://b.local:4223,10.0.0.3:4224", &servers, &why))
      << why;
  EXPECT_EQ(servers, (std::vector<std::string>{"nats://a:4222", "nats://b.local:4223",
                                               "nats://10.0.0.3:4224"}));
}

TEST(BusUri, NamesTheBadElement) {
  std::vector<std::string> servers;
  std::string why;
  EXPECT_FALSE(ParseBusUri("", &servers, &why));
  EXPECT_FALSE(ParseBusUri("http://a:1", &servers, &why));
  EXPECT_NE(why.find("nats://"), std::string::npos) << why;
  EXPECT_FALSE(ParseBusUri("nats://a:4222,b", &servers, &why));
  EXPECT_NE(why.find("element 1 \"b\""), std::string::npos) << why;
  EXPECT_FALSE(ParseBusUri("nats://a:99999", &servers, &why));
  EXPECT_NE(why.find("port"), std::string::npos) << why;
  EXPECT_FALSE(ParseBusUri("nats://a:1,", &servers, &why));
  EXPECT_FALSE(ParseBusUri("nats://a b:1", &servers, &why));
}

TEST(Shard, IsFnv1aOfTheTagModTheShardCount) {
  // FNV-1a 64 of "a": (14695981039346656037 ^ 0x61) * 1099511628211 mod 2^64 = 0xaf63dc4c8601ec8c;
  // its low three bits are 100: shard 4 of 8, and 0xaf63dc4c8601ec8c mod 3 = 1.
  EXPECT_EQ(ShardOf("a", 8), 4);
  EXPECT_EQ(ShardOf("a", 3), 1);
  EXPECT_EQ(ShardOf("anything", 1), 0);
  std::set<int> seen;
  for (int i = 0; i < 200; ++i) seen.insert(ShardOf("agv-" + std::to_string(i), 8));
  EXPECT_EQ(seen.size(), 8u);  // 200 tags leave no shard empty
}

TEST(SubjectToken, ReplacesWhatASubjectCannotHold) {
  EXPECT_EQ(SubjectToken("Hall 3.b>*"), "Hall_3_b__");
  EXPECT_EQ(SubjectToken("agri-warehouse"), "agri-warehouse");
  EXPECT_EQ(SubjectToken(""), "_");
}

TEST(Bus, ConnectNamesTheServerWhenNoneListens) {
  std::unique_ptr<Bus> bus;
  BusOptions options;
  options.connect_timeout_ms = 500;
  const core::Status s = Bus::Connect("nats://127.0.0.1:1", options, &bus);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("nats://127.0.0.1:1"), std::string::npos) << s.message();
}

TEST(Bus, PublishReturnsOnceStoredAndAPullConsumerGetsItUntilAcked) {
  NatsServer nats;
  if (!nats.ok()) GTEST_SKIP() << nats.why();
  auto bus = ConnectTo(nats);
  ASSERT_TRUE(bus);
  StreamOptions stream;
  stream.name = "T";
  stream.subjects = {"t.>"};
  ASSERT_TRUE(bus->EnsureStream(stream).ok());
  ASSERT_TRUE(bus->EnsureStream(stream).ok());  // again: updated in place, not an error
  ASSERT_TRUE(bus->Publish("t.1", "one").ok());
  ASSERT_TRUE(bus->Publish("t.2", "two").ok());
  // Nothing stores subject u.1: JetStream has no stream for it, so no ack comes.
  EXPECT_FALSE(bus->Publish("u.1", "lost").ok());

  std::unique_ptr<PullConsumer> consumer;
  ASSERT_TRUE(bus->Consumer("T", "c1", "t.1", 1.0, &consumer).ok());
  std::vector<Message> got;
  ASSERT_TRUE(consumer->Fetch(10, 5000, &got).ok());
  ASSERT_EQ(got.size(), 1u);  // the filter keeps t.2 out
  EXPECT_EQ(got[0].data(), "one");
  EXPECT_EQ(got[0].subject(), "t.1");
  EXPECT_EQ(got[0].deliveries(), 1u);
  // Not acked: delivered again after the 1 s ack wait.
  got.clear();
  for (int i = 0; i < 20 && got.empty(); ++i) ASSERT_TRUE(consumer->Fetch(10, 500, &got).ok());
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].data(), "one");
  EXPECT_EQ(got[0].deliveries(), 2u);
  ASSERT_TRUE(got[0].Ack().ok());
  // Acked: never again, even after more than the ack wait; a second consumer bound to the same
  // durable name resumes where the first left off.
  consumer.reset();
  ASSERT_TRUE(bus->Consumer("T", "c1", "t.1", 1.0, &consumer).ok());
  ASSERT_TRUE(bus->Publish("t.1", "three").ok());
  got.clear();
  ASSERT_TRUE(consumer->Fetch(10, 3000, &got).ok());
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].data(), "three");
  ASSERT_TRUE(got[0].Ack().ok());
  got.clear();
  ASSERT_TRUE(consumer->Fetch(10, 1500, &got).ok());
  EXPECT_TRUE(got.empty());
}

TEST(Bus, APublishRetriedWithItsMessageIdIsStoredOnce) {
  NatsServer nats;
  if (!nats.ok()) GTEST_SKIP() << nats.why();
  auto bus = ConnectTo(nats);
  ASSERT_TRUE(bus);
  StreamOptions stream;
  stream.name = "D";
  stream.subjects = {"d"};
  ASSERT_TRUE(bus->EnsureStream(stream).ok());
  ASSERT_TRUE(bus->Publish("d", "x", "id-1").ok());
  ASSERT_TRUE(bus->Publish("d", "x", "id-1").ok());  // the retry: acked as a duplicate
  ASSERT_TRUE(bus->Publish("d", "y", "id-2").ok());
  std::unique_ptr<PullConsumer> consumer;
  ASSERT_TRUE(bus->Consumer("D", "c", "d", 30.0, &consumer).ok());
  std::vector<Message> got;
  for (int i = 0; i < 10 && got.size() < 2; ++i) ASSERT_TRUE(consumer->Fetch(10, 500, &got).ok());
  ASSERT_EQ(got.size(), 2u);
  EXPECT_EQ(got[0].data(), "x");
  EXPECT_EQ(got[1].data(), "y");
  EXPECT_LT(got[0].stream_sequence(), got[1].stream_sequence());
}

TEST(Bus, PlainSubscribersGetPlainPublishes) {
  NatsServer nats;
  if (!nats.ok()) GTEST_SKIP() << nats.why();
  auto bus = ConnectTo(nats);
  ASSERT_TRUE(bus);
  std::mutex mu;
  std::condition_variable cv;
  std::vector<std::string> got;
  std::unique_ptr<Subscription> sub;
  ASSERT_TRUE(bus->Subscribe(
                     "live.*",
                     [&](std::string_view subject, std::string_view data) {
                       std::lock_guard<std::mutex> lock(mu);
                       got.push_back(std::string(subject) + "=" + std::string(data));
                       cv.notify_all();
                     },
                     &sub)
                  .ok());
  ASSERT_TRUE(bus->PublishPlain("live.a", "1").ok());
  ASSERT_TRUE(bus->PublishPlain("other", "2").ok());
  ASSERT_TRUE(bus->PublishPlain("live.b", "3").ok());
  std::unique_lock<std::mutex> lock(mu);
  ASSERT_TRUE(cv.wait_for(lock, std::chrono::seconds(10), [&] { return got.size() >= 2; }));
  EXPECT_EQ(got, (std::vector<std::string>{"live.a=1", "live.b=3"}));
}

TEST(Bus, KeyValueCreateAndUpdateLetOneWriterWinAndEntriesExpire) {
  NatsServer nats;
  if (!nats.ok()) GTEST_SKIP() << nats.why();
  auto bus = ConnectTo(nats);
  ASSERT_TRUE(bus);
  std::unique_ptr<KeyValue> kv;
  const core::Status opened = bus->OpenKeyValue("leases", 1.0, 1, &kv);
  ASSERT_TRUE(opened.ok()) << opened.message();
  core::Status status;
  std::uint64_t rev = 0;
  std::uint64_t rev2 = 0;
  EXPECT_FALSE(kv->Get("shard-0", &status).has_value());
  ASSERT_TRUE(status.ok()) << status.message();
  ASSERT_TRUE(kv->Create("shard-0", "node-a", &rev, &status)) << status.message();
  EXPECT_FALSE(kv->Create("shard-0", "node-b", &rev2, &status));  // taken
  EXPECT_TRUE(status.ok()) << status.message();
  ASSERT_TRUE(kv->Update("shard-0", "node-a", rev, &rev2, &status)) << status.message();
  EXPECT_GT(rev2, rev);
  EXPECT_FALSE(kv->Update("shard-0", "node-b", rev, &rev, &status));  // stale revision
  EXPECT_TRUE(status.ok()) << status.message();
  auto entry = kv->Get("shard-0", &status);
  ASSERT_TRUE(entry.has_value());
  EXPECT_EQ(entry->value, "node-a");
  // Not renewed: the entry expires with the bucket's 1 s TTL, and another writer may create it.
  bool expired = false;
  for (int i = 0; i < 100 && !expired; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    expired = !kv->Get("shard-0", &status).has_value();
  }
  ASSERT_TRUE(expired);
  EXPECT_TRUE(kv->Create("shard-0", "node-b", &rev, &status)) << status.message();
}

TEST(Bus, KeyValueListsLiveKeysAndADeletedKeyCanBeCreatedAgain) {
  NatsServer nats;
  if (!nats.ok()) GTEST_SKIP() << nats.why();
  auto bus = ConnectTo(nats);
  ASSERT_TRUE(bus);
  std::unique_ptr<KeyValue> kv;
  ASSERT_TRUE(bus->OpenKeyValue("leases2", 60.0, 1, &kv).ok());
  std::vector<std::string> keys;
  ASSERT_TRUE(kv->Keys(&keys).ok());
  EXPECT_TRUE(keys.empty());
  core::Status status;
  std::uint64_t rev = 0;
  ASSERT_TRUE(kv->Create("site.node.a", "a", &rev, &status)) << status.message();
  ASSERT_TRUE(kv->Create("site.shard.0", "a", &rev, &status)) << status.message();
  ASSERT_TRUE(kv->Create("site.shard.1", "a", &rev, &status)) << status.message();
  ASSERT_TRUE(kv->Delete("site.shard.1").ok());
  ASSERT_TRUE(kv->Keys(&keys).ok());
  std::set<std::string> got(keys.begin(), keys.end());
  EXPECT_EQ(got, (std::set<std::string>{"site.node.a", "site.shard.0"}));  // not the deleted one
  // A lease given back (deleted) is free: another node creates it.
  EXPECT_FALSE(kv->Get("site.shard.1", &status).has_value());
  EXPECT_TRUE(kv->Create("site.shard.1", "b", &rev, &status)) << status.message();
  EXPECT_EQ(kv->Get("site.shard.1", &status)->value, "b");
}

TEST(Bus, AConsumerRecreatedAtItsAckFloorRedeliversADeadHoldersMessagesAtOnceInOrder) {
  NatsServer nats;
  if (!nats.ok()) GTEST_SKIP() << nats.why();
  auto bus = ConnectTo(nats);
  ASSERT_TRUE(bus);
  StreamOptions stream;
  stream.name = "R";
  stream.subjects = {"r.>"};
  ASSERT_TRUE(bus->EnsureStream(stream).ok());
  for (int i = 1; i <= 6; ++i) {
    ASSERT_TRUE(bus->Publish("r.a", "m" + std::to_string(i)).ok());
    ASSERT_TRUE(bus->Publish("r.b", "other").ok());
  }
  ConsumerState state;
  ASSERT_TRUE(bus->ConsumerInfo("R", "d", &state).ok());
  EXPECT_FALSE(state.exists);
  std::unique_ptr<PullConsumer> holder;
  ASSERT_TRUE(bus->Consumer("R", "d", "r.a", 60.0, &holder).ok());
  std::vector<Message> got;
  ASSERT_TRUE(holder->Fetch(4, 5000, &got).ok());
  ASSERT_EQ(got.size(), 4u);
  ASSERT_TRUE(got[0].Ack().ok());
  ASSERT_TRUE(got[1].Ack().ok());
  // The holder dies with m3 and m4 in flight (60 s ack wait).
  ASSERT_TRUE(bus->ConsumerInfo("R", "d", &state).ok());
  EXPECT_TRUE(state.exists);
  EXPECT_EQ(state.ack_pending, 2u);
  EXPECT_EQ(state.pending, 2u);
  // The floor is at m2 or past it over the filtered-out messages after it, short of m3.
  EXPECT_GE(state.ack_floor, got[1].stream_sequence());
  EXPECT_LT(state.ack_floor, got[2].stream_sequence());
  const std::uint64_t start = state.ack_floor + 1;
  got.clear();
  holder.reset();
  ASSERT_TRUE(bus->DeleteConsumer("R", "d").ok());
  ASSERT_TRUE(bus->DeleteConsumer("R", "d").ok());  // absent: not an error
  std::unique_ptr<PullConsumer> next;
  ASSERT_TRUE(bus->Consumer("R", "d", "r.a", 60.0, &next, start).ok());
  ASSERT_TRUE(next->Fetch(10, 5000, &got).ok());
  std::vector<std::string> data;
  for (Message& m : got) data.emplace_back(m.data());
  EXPECT_EQ(data, (std::vector<std::string>{"m3", "m4", "m5", "m6"}));
  for (Message& m : got) ASSERT_TRUE(m.Ack().ok());
  // Bound again later (no start given), it resumes where it is.
  next.reset();
  ASSERT_TRUE(bus->Publish("r.a", "m7").ok());
  ASSERT_TRUE(bus->Consumer("R", "d", "r.a", 60.0, &next).ok());
  got.clear();
  ASSERT_TRUE(next->Fetch(10, 5000, &got).ok());
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(got[0].data(), "m7");
}

}  // namespace
}  // namespace rtls::bus
