#include "server/bus_node.h"

#include <unistd.h>

#include <atomic>
#include <charconv>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <random>
#include <set>
#include <thread>
#include <utility>

#include "bus/bus.h"
#include "core/fix_json.h"
#include "db/track_chunk.h"
#include "db/track_store.h"
#include "db/wall_clock.h"
#include "server/json_writer.h"

namespace rtls::server {
namespace {

constexpr const char* kReportStream = "RTLS_REPORTS";
constexpr const char* kMqttStream = "RTLS_MQTT";
constexpr const char* kLeaseBucket = "RTLS_LEASES";
constexpr const char* kReportHeader = "rtls1 ";
// A shard's fix output is split into messages of about this size (NATS' max_payload is 1 MiB).
constexpr std::size_t kFixMessageBytes = 256 * 1024;

std::uint64_t Fnv1a(std::string_view text, std::uint64_t h = 14695981039346656037ull) {
  for (unsigned char c : text) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}

std::string Hex(std::uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

void AppendNumber(double v, std::string* out) { core::AppendJsonNumber(v, out); }

}  // namespace

bool ParseRole(std::string_view text, Role* role) {
  if (text == "all")
    *role = Role::kAll;
  else if (text == "ingest")
    *role = Role::kIngest;
  else if (text == "engine")
    *role = Role::kEngine;
  else if (text == "api")
    *role = Role::kApi;
  else
    return false;
  return true;
}

const char* RoleName(Role role) {
  switch (role) {
    case Role::kIngest:
      return "ingest";
    case Role::kEngine:
      return "engine";
    case Role::kApi:
      return "api";
    default:
      return "all";
  }
}

std::string EncodeReportMessage(double recv, const std::vector<std::string_view>& reports) {
  std::string out = kReportHeader;
  AppendNumber(recv, &out);
  for (std::string_view r : reports) {
    out.push_back('\n');
    out.append(r);
  }
  return out;
}

bool DecodeReportMessage(std::string_view message, double* recv, std::string_view* body) {
  const std::string_view header(kReportHeader);
  if (message.substr(0, header.size()) != header) return false;
  const std::size_t eol = message.find('\n');
  const std::string_view number = message.substr(
      header.size(), (eol == std::string_view::npos ? message.size() : eol) - header.size());
  const std::string text(number);
  char* end = nullptr;
  *recv = std::strtod(text.c_str(), &end);
  if (text.empty() || end != text.c_str() + text.size() || !std::isfinite(*recv)) return false;
  *body = eol == std::string_view::npos ? std::string_view() : message.substr(eol + 1);
  return true;
}

std::string EncodeFixMessage(const core::EngineOutput& output) {
  std::string out;
  for (const core::Fix& f : output.fixes) {
    core::AppendFixJson(f, &out);
    out.push_back('\n');
  }
  for (const core::ZoneEvent& e : output.events) {
    out += "E " + e.tag + " " + e.zone + (e.enter ? " enter " : " exit ");
    AppendNumber(e.t, &out);
    out.push_back('\n');
  }
  return out;
}

bool DecodeFixMessage(std::string_view message, core::EngineOutput* output) {
  while (!message.empty()) {
    std::size_t eol = message.find('\n');
    if (eol == std::string_view::npos) eol = message.size();
    const std::string_view line = message.substr(0, eol);
    message.remove_prefix(std::min(message.size(), eol + 1));
    if (line.empty()) continue;
    if (line[0] == 'E') {
      // "E <tag> <zone> enter|exit <t>": ids hold no spaces (CONTRACT.md: [A-Za-z0-9._:-]).
      std::vector<std::string_view> parts;
      std::size_t start = 0;
      while (start <= line.size()) {
        std::size_t sp = line.find(' ', start);
        if (sp == std::string_view::npos) sp = line.size();
        parts.push_back(line.substr(start, sp - start));
        start = sp + 1;
      }
      if (parts.size() != 5 || (parts[3] != "enter" && parts[3] != "exit")) return false;
      core::ZoneEvent e;
      e.tag = std::string(parts[1]);
      e.zone = std::string(parts[2]);
      e.enter = parts[3] == "enter";
      const std::string t(parts[4]);
      char* end = nullptr;
      e.t = std::strtod(t.c_str(), &end);
      if (t.empty() || end != t.c_str() + t.size() || !std::isfinite(e.t)) return false;
      output->events.push_back(std::move(e));
      continue;
    }
    core::Fix fix;
    if (!db::chunk::ParseFixJson(line, &fix)) return false;
    output->fixes.push_back(std::move(fix));
  }
  return true;
}

struct BusNode::Impl {
  using Clock = std::chrono::steady_clock;

  // A shard this node holds the lease of, and the thread that consumes it. Lease thread only,
  // except `stop` and `done`.
  struct Shard {
    int k = 0;
    std::uint64_t revision = 0;  // of our lease entry
    // When the last successful write of it was sent (steady clock, ns): the shard's thread reads
    // it too, and fetches nothing while it is older than the fence (60 % of the TTL).
    std::atomic<std::int64_t> renewed_ns{0};
    Clock::time_point acquired;
    bool releasing = false;  // given up for balance: the key is deleted once the thread is done
    std::atomic<bool> stop{false};
    std::atomic<bool> done{false};
    std::thread thread;
  };

  BusNodeOptions options;
  std::string site_token;
  std::string fix_subject;
  std::string node_id;  // in the lease entries: <host>-<pid>-<random>
  std::unique_ptr<bus::Bus> bus;
  Pipeline* pipeline = nullptr;
  db::TrackWriter* writer = nullptr;
  db::TrackStore* store = nullptr;
  DecodeContext decode;
  Metrics* metrics = nullptr;
  std::unique_ptr<bus::Subscription> fix_sub;
  std::unique_ptr<bus::KeyValue> leases;  // engine roles
  std::thread lease_thread;
  std::map<int, std::unique_ptr<Shard>> owned;    // lease thread only
  std::vector<std::unique_ptr<Shard>> abandoned;  // lost leases whose threads still finish
  std::map<int, std::string> last_holder;         // lease thread only: who held a shard last
  std::atomic<bool> stopping{false};

  // For /healthz, under `mu`: a shard whose consumer fails, the shards owned, what was lost and
  // taken over.
  struct Takeover {
    int shard = 0;
    std::string from;     // the previous holder, "" when none was seen
    double at = 0.0;      // wall clock, s
    double took_s = 0.0;  // from the lease to consuming (the rebuild from the store included)
  };
  mutable std::mutex mu;
  std::map<int, std::string> shard_errors;
  std::vector<int> owned_view;
  int engines_seen = 0;
  std::deque<std::string> lease_losses;  // newest last, at most 16
  std::deque<Takeover> takeovers;        // newest last, at most 32
  std::string lease_error;               // the last lease round's bus error, "" when fine

  std::atomic<std::int64_t> published{0};       // report messages acked by JetStream
  std::atomic<std::int64_t> publish_errors{0};  // report publishes that failed (503)
  std::atomic<std::int64_t> consumed{0};        // report messages processed and acked
  std::atomic<std::int64_t> redelivered{0};     // ... of which delivered more than once
  std::atomic<std::int64_t> poison{0};          // report messages that do not decode (acked)
  std::atomic<std::int64_t> ack_errors{0};
  std::atomic<std::int64_t> fix_messages_out{0};
  std::atomic<std::int64_t> fix_messages_in{0};
  std::atomic<std::int64_t> fix_messages_bad{0};
  std::atomic<std::int64_t> fix_publish_errors{0};
  std::atomic<std::int64_t> mqtt_bodies{0};    // MQTT bodies handled (acked)
  std::atomic<std::int64_t> mqtt_rejected{0};  // reports rejected in them (logged)
  std::atomic<std::int64_t> mqtt_refused{0};   // bodies refused whole (4xx; logged, dropped)
  std::atomic<std::int64_t> mqtt_retried{0};   // bodies answered 503 (left for redelivery)
  std::atomic<std::int64_t> leases_acquired{0};
  std::atomic<std::int64_t> leases_lost{0};
  std::atomic<std::int64_t> leases_released{0};
  std::atomic<std::int64_t> consumer_resets{0};  // a dead holder's in-flight messages taken back
  std::atomic<std::int64_t> tags_resumed{0};     // tags whose track restarted from the store
  BusNode::BodyHandler mqtt_handler;
  std::thread mqtt_thread;

  static std::int64_t Ns(Clock::time_point t) {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(t.time_since_epoch()).count();
  }
  std::int64_t FenceNs() const {
    return static_cast<std::int64_t>(options.settings.lease_ttl_s * 0.6 * 1e9);
  }

  bool Engines() const { return options.role == Role::kEngine || options.role == Role::kAll; }

  std::string ShardSubject(int shard) const {
    return "rtls." + site_token + ".shard." + std::to_string(shard);
  }
  std::string ShardDurable(int shard) const {
    return "engine_" + site_token + "_" + std::to_string(shard);
  }
  std::string ShardKey(int shard) const { return site_token + ".shard." + std::to_string(shard); }
  std::string NodeKeyPrefix() const { return site_token + ".node."; }

  void SetShardError(int shard, std::string why) {
    std::lock_guard<std::mutex> lock(mu);
    if (why.empty()) {
      shard_errors.erase(shard);
    } else {
      shard_errors[shard] = std::move(why);
    }
  }

  bool SleepUnless(const std::atomic<bool>& flag, std::chrono::milliseconds d) {
    const auto until = Clock::now() + d;
    while (!stopping.load() && !flag.load() && Clock::now() < until) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return !stopping.load() && !flag.load();
  }
  bool SleepUnlessStopping(std::chrono::milliseconds d) { return SleepUnless(stopping, d); }

  // Before consuming a shard it has just taken: every tag of the shard restarts from its latest
  // stored fix (Engine::Resume), and a previous holder's in-flight messages (delivered, never
  // acked: it died) come again at once, in order, from the consumer's ack floor, instead of
  // after the ack wait behind newer ones. False when stopping.
  bool TakeUp(Shard& shard, std::unique_ptr<bus::PullConsumer>* consumer) {
    const int k = shard.k;
    while (!stopping.load() && !shard.stop.load()) {
      std::vector<core::Fix> mine;
      if (store != nullptr) {
        try {
          for (core::Fix& f : store->LatestFixes()) {
            if (bus::ShardOf(f.tag, options.settings.shards) == k) mine.push_back(std::move(f));
          }
        } catch (const std::exception& e) {
          SetShardError(k, std::string("store: latest fixes: ") + e.what());
          if (!SleepUnless(shard.stop, std::chrono::milliseconds(500))) return false;
          continue;
        }
      }
      const std::size_t n = mine.size();
      if (n > 0 && !pipeline->Resume(std::move(mine), std::chrono::seconds(10))) {
        SetShardError(k, "engine: the tracks were not resumed within 10 s");
        if (!SleepUnless(shard.stop, std::chrono::milliseconds(500))) return false;
        continue;
      }
      tags_resumed.fetch_add(static_cast<std::int64_t>(n), std::memory_order_relaxed);
      bus::ConsumerState state;
      core::Status s = bus->ConsumerInfo(kReportStream, ShardDurable(k), &state);
      std::uint64_t start = 0;
      if (s.ok() && state.exists && state.ack_pending > 0) {
        s = bus->DeleteConsumer(kReportStream, ShardDurable(k));
        start = state.ack_floor + 1;
        if (s.ok()) consumer_resets.fetch_add(1, std::memory_order_relaxed);
      }
      if (s.ok()) {
        s = bus->Consumer(kReportStream, ShardDurable(k), ShardSubject(k),
                          options.settings.ack_wait_s, consumer, start);
      }
      if (!s.ok()) {
        SetShardError(k, s.message());
        if (!SleepUnless(shard.stop, std::chrono::milliseconds(500))) return false;
        continue;
      }
      SetShardError(k, "");
      return true;
    }
    return false;
  }

  // One shard: fetch, decode, submit in order, wait until the fixes are committed, then ack. A
  // message is acked only after its fixes are in the store, so a crash before that redelivers it
  // (the store's upsert on (tag, t) keeps a redelivered fix once). Runs while this node holds
  // the shard's lease.
  void RunShard(Shard& shard) {
    const int k = shard.k;
    std::unique_ptr<bus::PullConsumer> consumer;
    DecodeContext context = decode;
    if (TakeUp(shard, &consumer)) {
      const double took = std::chrono::duration<double>(Clock::now() - shard.acquired).count();
      std::lock_guard<std::mutex> lock(mu);
      for (auto it = takeovers.rbegin(); it != takeovers.rend(); ++it) {
        if (it->shard == k) {
          it->took_s = took;
          break;
        }
      }
    }
    while (consumer && !stopping.load() && !shard.stop.load()) {
      if (Ns(Clock::now()) - shard.renewed_ns.load() > FenceNs()) {
        // The lease was not renewed lately (this process was stalled, or the bus is away):
        // nothing more until the lease thread has renewed it or given the shard up.
        SleepUnless(shard.stop, std::chrono::milliseconds(50));
        continue;
      }
      std::vector<bus::Message> messages;
      const core::Status fetched = consumer->Fetch(options.settings.fetch_batch, 250, &messages);
      if (!fetched.ok()) {
        // The bus away (libnats reconnects), or the consumer deleted by a node that took the
        // shard while this one had lost touch: the lease thread then stops this one. Never
        // created again here (a new consumer would start at the stream's first message).
        SetShardError(k, fetched.message());
        SleepUnless(shard.stop, std::chrono::milliseconds(200));
        continue;
      }
      SetShardError(k, "");
      if (messages.empty()) continue;
      // The engine's receive time is when it took the messages from the bus, not the ingest
      // node's (which a backlog in the stream makes old): the pipeline admits by the age of what
      // it holds, and a batch that counts as late on arrival lets no next one in until it has been
      // committed, one at a time.
      const double taken = db::WallClockNow();
      bool submitted_all = true;
      for (bus::Message& m : messages) {
        if (m.deliveries() > 1) redelivered.fetch_add(1, std::memory_order_relaxed);
        double recv = 0.0;
        std::string_view body;
        if (!DecodeReportMessage(m.data(), &recv, &body)) {
          poison.fetch_add(1, std::memory_order_relaxed);
          std::fprintf(stderr, "rtls-server: bus: %s seq %llu is not a report message; dropped\n",
                       m.subject().c_str(), static_cast<unsigned long long>(m.stream_sequence()));
          continue;
        }
        // Checked at ingest already: no clock checks against a receive time long past.
        DecodeResult decoded = DecodeReports(body, true, context, 0.0);
        metrics->engine_refused.fetch_add(static_cast<std::int64_t>(decoded.rejected.size()),
                                          std::memory_order_relaxed);
        if (decoded.measurements.empty()) continue;
        // Backpressure: the message waits (unacked) until the pipeline has room.
        while (true) {
          const SubmitResult r =
              pipeline->Submit(decoded.measurements, taken,
                               context.keep_raw ? decoded.raw : std::vector<std::string>{});
          if (r == SubmitResult::kQueued) break;
          if (r == SubmitResult::kStopped || !SleepUnlessStopping(std::chrono::milliseconds(5))) {
            submitted_all = false;
            break;
          }
        }
        if (!submitted_all) break;
      }
      if (!submitted_all) break;  // stopping: the unacked rest comes again to whoever owns it
      const auto wait = std::chrono::milliseconds(
          static_cast<std::int64_t>(options.settings.ack_wait_s * 1000.0 / 2.0));
      if (!pipeline->WaitProcessed(wait) || (writer != nullptr && !writer->Flush(wait))) {
        SetShardError(k, "fixes not committed within half the ack wait; redelivery follows");
        continue;
      }
      // Acks without waiting for each confirmation (a synchronous ack is a round trip through
      // the stream's replicas, the engine's bottleneck on a 3-node cluster): an ack lost on the
      // way redelivers the message after the ack wait, which the store's upsert makes harmless.
      for (bus::Message& m : messages) {
        if (m.AckAsync().ok()) {
          consumed.fetch_add(1, std::memory_order_relaxed);
        } else {
          ack_errors.fetch_add(1, std::memory_order_relaxed);
        }
      }
    }
    // The acks sent (asynchronously) reach the server before the lease goes to another node,
    // which would otherwise see them in flight and take those messages again.
    const core::Status flushed = bus->Flush(2000);
    if (!flushed.ok()) ack_errors.fetch_add(1, std::memory_order_relaxed);
    SetShardError(k, "");
    shard.done.store(true);
  }

  void NoteLoss(std::string what) {
    std::fprintf(stderr, "rtls-server: bus: %s\n", what.c_str());
    leases_lost.fetch_add(1, std::memory_order_relaxed);
    std::lock_guard<std::mutex> lock(mu);
    lease_losses.push_back(std::move(what));
    while (lease_losses.size() > 16) lease_losses.pop_front();
  }

  void StartShard(int k, std::uint64_t revision, Clock::time_point sent) {
    auto shard = std::make_unique<Shard>();
    shard->k = k;
    shard->revision = revision;
    shard->renewed_ns.store(Ns(sent));
    shard->acquired = Clock::now();
    Shard* raw = shard.get();
    {
      std::lock_guard<std::mutex> lock(mu);
      const auto holder = last_holder.find(k);
      takeovers.push_back(
          Takeover{k, holder == last_holder.end() ? "" : holder->second, db::WallClockNow(), 0.0});
      while (takeovers.size() > 32) takeovers.pop_front();
    }
    leases_acquired.fetch_add(1, std::memory_order_relaxed);
    shard->thread = std::thread([this, raw] { RunShard(*raw); });
    owned[k] = std::move(shard);
  }

  // Stops consuming `k` now (the lease is gone or no longer safe to hold); its thread finishes
  // its current batch on its own.
  void Abandon(int k) {
    auto it = owned.find(k);
    if (it == owned.end()) return;
    it->second->stop.store(true);
    abandoned.push_back(std::move(it->second));
    owned.erase(it);
  }

  // At stop: a lease or the node entry deleted, so that the others need not wait for the TTL
  // (it expires anyway when this fails).
  void GiveBack(const std::string& key) {
    const core::Status s = leases->Delete(key);
    if (!s.ok()) std::fprintf(stderr, "rtls-server: bus: %s\n", s.message().c_str());
  }

  void PublishView(int engines) {
    std::vector<int> view;
    for (const auto& [k, shard] : owned) {
      if (!shard->releasing) view.push_back(k);
    }
    std::lock_guard<std::mutex> lock(mu);
    owned_view = std::move(view);
    engines_seen = engines;
  }

  // The leases (docs/cluster.md): every third of the TTL this node renews its own entry and its
  // shards' leases (create/update with revision in the KV bucket, whose TTL expires an entry not
  // renewed), counts the live engine nodes, gives up shards beyond its fair share (ceil(shards /
  // engines); after their thread has finished, so that two nodes never consume one shard) and
  // takes free shards up to it. A lease that another node holds now, or that could not be
  // renewed for 60 % of the TTL (the bus gone: another may take it at 100 %), is lost: its shard
  // stops at once.
  void RunLeases() {
    const double ttl = options.settings.lease_ttl_s;
    const auto period = std::chrono::milliseconds(static_cast<std::int64_t>(ttl * 1000.0 / 3.0));
    const auto fence = std::chrono::milliseconds(static_cast<std::int64_t>(ttl * 600.0));
    const int n = options.settings.shards;
    const std::string node_key = NodeKeyPrefix() + node_id;
    std::uint64_t node_revision = 0;
    int engines = 1;
    int over_rounds = 0;  // rounds in a row this node held more than its share
    while (!stopping.load()) {
      const Clock::time_point round = Clock::now();
      std::string error;
      core::Status st;
      // This node's own entry: how the others count the engines.
      bool wrote = node_revision > 0 &&
                   leases->Update(node_key, node_id, node_revision, &node_revision, &st);
      if (!wrote && st.ok()) wrote = leases->Create(node_key, node_id, &node_revision, &st);
      if (!st.ok()) error = st.message();
      // Renew.
      std::vector<int> lost;
      for (auto& [k, shard] : owned) {
        const Clock::time_point sent = Clock::now();
        std::uint64_t revision = 0;
        if (leases->Update(ShardKey(k), node_id, shard->revision, &revision, &st)) {
          shard->revision = revision;
          shard->renewed_ns.store(Ns(sent));
          continue;
        }
        if (st.ok()) {
          core::Status gs;
          const std::optional<bus::KvEntry> now_held = leases->Get(ShardKey(k), &gs);
          const std::string who = now_held ? now_held->value : "nobody (it expired)";
          NoteLoss("shard " + std::to_string(k) + ": lease taken by " + who +
                   "; stopped consuming it");
          lost.push_back(k);
        } else {
          error = st.message();
          const std::int64_t age_ms = (Ns(sent) - shard->renewed_ns.load()) / 1000000;
          if (age_ms > fence.count()) {
            NoteLoss("shard " + std::to_string(k) + ": lease not renewed for " +
                     std::to_string(age_ms) + " ms (" + st.message() + "); stopped consuming it");
            lost.push_back(k);
          }
        }
      }
      for (int k : lost) Abandon(k);
      // Finished threads: lost ones are joined; released ones also give their lease back.
      for (auto it = abandoned.begin(); it != abandoned.end();) {
        if ((*it)->done.load()) {
          (*it)->thread.join();
          it = abandoned.erase(it);
        } else {
          ++it;
        }
      }
      for (auto it = owned.begin(); it != owned.end();) {
        Shard& shard = *it->second;
        if (shard.releasing && shard.done.load()) {
          shard.thread.join();
          if (leases->Delete(ShardKey(it->first)).ok()) {
            leases_released.fetch_add(1, std::memory_order_relaxed);
          }
          it = owned.erase(it);
        } else {
          ++it;
        }
      }
      // Live engines: this one and every other node entry.
      std::vector<std::string> keys;
      if (leases->Keys(&keys).ok()) {
        int count = 0;
        bool self = false;
        for (const std::string& key : keys) {
          if (key.rfind(NodeKeyPrefix(), 0) != 0) continue;
          ++count;
          if (key == node_key) self = true;
        }
        engines = std::max(1, count + (self ? 0 : 1));
      }
      const int fair = (n + engines - 1) / engines;
      // Beyond the fair share two rounds in a row (one odd count moves no shard): give up the
      // highest shards (their threads stop first).
      int holding = 0;
      for (const auto& [k, shard] : owned) holding += shard->releasing ? 0 : 1;
      over_rounds = holding > fair ? over_rounds + 1 : 0;
      for (auto it = owned.rbegin(); it != owned.rend() && holding > fair && over_rounds >= 2;
           ++it) {
        if (it->second->releasing) continue;
        it->second->releasing = true;
        it->second->stop.store(true);
        --holding;
      }
      // Below it: free shards, lowest first. Every other shard's holder is read too (/healthz
      // names whom a shard was taken from).
      for (int k = 0; k < n && error.empty(); ++k) {
        if (owned.count(k) > 0) continue;
        core::Status gs;
        const std::optional<bus::KvEntry> held = leases->Get(ShardKey(k), &gs);
        if (!gs.ok()) {
          error = gs.message();
          break;
        }
        if (held) {
          last_holder[k] = held->value;
          continue;
        }
        if (static_cast<int>(owned.size()) >= fair) continue;
        bool busy = false;
        for (const auto& a : abandoned) busy = busy || a->k == k;
        if (busy) continue;  // our own old thread still finishing
        const Clock::time_point sent = Clock::now();
        std::uint64_t revision = 0;
        if (leases->Create(ShardKey(k), node_id, &revision, &gs)) {
          StartShard(k, revision, sent);
        } else if (!gs.ok()) {
          error = gs.message();
        }
      }
      PublishView(engines);
      {
        std::lock_guard<std::mutex> lock(mu);
        lease_error = error;
      }
      const auto next = round + period;
      while (!stopping.load() && Clock::now() < next) {
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    }
    // Stop: every shard finishes what it fetched, then its lease goes back at once (the others
    // need not wait for the TTL), and this node's entry too.
    for (auto& [k, shard] : owned) shard->stop.store(true);
    for (auto& [k, shard] : owned) {
      if (shard->thread.joinable()) shard->thread.join();
      GiveBack(ShardKey(k));
    }
    owned.clear();
    for (auto& shard : abandoned) {
      if (shard->thread.joinable()) shard->thread.join();
    }
    abandoned.clear();
    GiveBack(node_key);
    PublishView(engines);
  }

  // MQTT bodies (RTLS_MQTT, rtls.<site>.reports): the ingest path, then ack.
  void RunMqtt() {
    const std::string durable = "mqtt_ingest_" + site_token;
    const std::string subject = "rtls." + site_token + ".reports";
    std::unique_ptr<bus::PullConsumer> consumer;
    while (!stopping.load()) {
      if (!consumer) {
        const core::Status s =
            bus->Consumer(kMqttStream, durable, subject, options.settings.ack_wait_s, &consumer);
        if (!s.ok()) {
          SetShardError(-1, s.message());
          consumer.reset();
          if (!SleepUnlessStopping(std::chrono::milliseconds(500))) break;
          continue;
        }
        SetShardError(-1, "");
      }
      std::vector<bus::Message> messages;
      const core::Status fetched = consumer->Fetch(64, 250, &messages);
      if (!fetched.ok()) {
        SetShardError(-1, fetched.message());
        if (!SleepUnlessStopping(std::chrono::milliseconds(200))) break;
        continue;
      }
      SetShardError(-1, "");
      for (bus::Message& m : messages) {
        std::string reply;
        const int status = mqtt_handler(m.data(), &reply);
        if (status == 503) {
          // Overloaded or no bus ack: not acked, so JetStream delivers it again after ack_wait.
          mqtt_retried.fetch_add(1, std::memory_order_relaxed);
          break;
        }
        if (status == 202) {
          const nlohmann::json answer = nlohmann::json::parse(reply, nullptr, false);
          if (answer.is_object() && answer.contains("rejected")) {
            for (const auto& r : answer["rejected"]) {
              mqtt_rejected.fetch_add(1, std::memory_order_relaxed);
              std::fprintf(stderr, "rtls-server: mqtt %s: rejected %s\n", m.subject().c_str(),
                           r.value("error", std::string()).c_str());
            }
          }
          mqtt_bodies.fetch_add(1, std::memory_order_relaxed);
        } else {
          mqtt_refused.fetch_add(1, std::memory_order_relaxed);
          std::fprintf(stderr, "rtls-server: mqtt %s: body refused (%d): %s\n", m.subject().c_str(),
                       status, reply.c_str());
        }
        if (!m.Ack().ok()) ack_errors.fetch_add(1, std::memory_order_relaxed);
      }
    }
  }
};

BusNode::BusNode() : impl_(std::make_unique<Impl>()) {}
BusNode::~BusNode() { Stop(); }

core::Status BusNode::Create(const BusNodeOptions& options, const core::Site& site,
                             Pipeline* pipeline, db::TrackWriter* writer, db::TrackStore* store,
                             DecodeContext decode, Metrics* metrics,
                             std::unique_ptr<BusNode>* out) {
  std::unique_ptr<BusNode> node(new BusNode());
  Impl& n = *node->impl_;
  n.options = options;
  if (n.options.settings.shards < 1) return core::Status::Error("bus.shards: at least 1");
  n.site_token = bus::SubjectToken(site.name);
  n.fix_subject = "rtls." + n.site_token + ".fixes";
  n.pipeline = pipeline;
  n.writer = writer;
  n.store = store;
  n.decode = decode;
  {
    char host[256] = {0};
    if (gethostname(host, sizeof(host) - 1) != 0) host[0] = '\0';
    std::random_device rd;
    char suffix[9];
    std::snprintf(suffix, sizeof(suffix), "%08x", static_cast<unsigned>(rd()));
    n.node_id = bus::SubjectToken(host) + "-" + std::to_string(getpid()) + "-" + suffix;
  }
  n.metrics = metrics;
  bus::BusOptions bus_options;
  bus_options.name = options.node_name.empty() ? std::string("rtls-") + RoleName(options.role) +
                                                     "-" + std::to_string(getpid())
                                               : options.node_name;
  core::Status s = bus::Bus::Connect(options.uri, bus_options, &n.bus);
  if (!s.ok()) return s;
  bus::StreamOptions reports;
  reports.name = kReportStream;
  reports.subjects = {"rtls.*.shard.*"};
  reports.replicas = options.settings.replicas;
  reports.max_age_s = options.settings.max_age_s;
  s = n.bus->EnsureStream(reports);
  if (!s.ok()) return core::Status::Error("--bus " + options.uri + ": " + s.message());
  // What the nats-server's MQTT listener receives on rtls/<site>/reports (QoS 1), kept until an
  // ingest node has handled it.
  bus::StreamOptions mqtt;
  mqtt.name = kMqttStream;
  mqtt.subjects = {"rtls.*.reports"};
  mqtt.replicas = options.settings.replicas;
  mqtt.max_age_s = options.settings.max_age_s;
  s = n.bus->EnsureStream(mqtt);
  if (!s.ok()) return core::Status::Error("--bus " + options.uri + ": " + s.message());
  if (n.Engines()) {
    // The shard leases: entries expire lease_ttl_s after their last write.
    s = n.bus->OpenKeyValue(kLeaseBucket, options.settings.lease_ttl_s, options.settings.replicas,
                            &n.leases);
    if (!s.ok()) return core::Status::Error("--bus " + options.uri + ": " + s.message());
  }
  *out = std::move(node);
  return core::Status::Ok();
}

core::Status BusNode::Run() {
  Impl& n = *impl_;
  core::Status s = core::Status::Ok();
  if (n.options.role == Role::kApi) {
    Pipeline* p = n.pipeline;
    Impl* impl = &n;
    s = n.bus->Subscribe(
        n.fix_subject,
        [p, impl](std::string_view, std::string_view data) {
          core::EngineOutput output;
          if (!DecodeFixMessage(data, &output)) {
            impl->fix_messages_bad.fetch_add(1, std::memory_order_relaxed);
            return;
          }
          impl->fix_messages_in.fetch_add(1, std::memory_order_relaxed);
          p->Observe(output);
        },
        &n.fix_sub);
    if (!s.ok()) return s;
  }
  const bool ingests = n.options.role == Role::kIngest || n.options.role == Role::kAll;
  if (ingests && n.mqtt_handler) n.mqtt_thread = std::thread([impl = &n] { impl->RunMqtt(); });
  if (n.Engines()) n.lease_thread = std::thread([impl = &n] { impl->RunLeases(); });
  return core::Status::Ok();
}

void BusNode::Stop() {
  Impl& n = *impl_;
  n.stopping.store(true);
  if (n.lease_thread.joinable()) n.lease_thread.join();  // it stops and joins the shards
  if (n.mqtt_thread.joinable()) n.mqtt_thread.join();
  n.fix_sub.reset();
}

void BusNode::SetMqttHandler(BodyHandler handle) { impl_->mqtt_handler = std::move(handle); }

Role BusNode::role() const { return impl_->options.role; }

core::Status BusNode::Publish(const std::vector<core::Measurement>& measurements,
                              const std::vector<std::string>& raw, double recv) {
  Impl& n = *impl_;
  if (raw.size() != measurements.size()) {
    return core::Status::Error("bus: each report's text is needed to publish it");
  }
  std::map<int, std::vector<std::string_view>> by_shard;
  for (std::size_t i = 0; i < measurements.size(); ++i) {
    by_shard[bus::ShardOf(core::TagOf(measurements[i]), n.options.settings.shards)].push_back(
        raw[i]);
  }
  for (const auto& [shard, reports] : by_shard) {
    std::uint64_t h = Fnv1a(n.site_token);
    for (std::string_view r : reports) h = Fnv1a(r, Fnv1a("\n", h));
    const std::string subject = n.ShardSubject(shard);
    const core::Status s = n.bus->Publish(subject, EncodeReportMessage(recv, reports), Hex(h));
    if (!s.ok()) {
      n.publish_errors.fetch_add(1, std::memory_order_relaxed);
      return s;
    }
    n.published.fetch_add(1, std::memory_order_relaxed);
  }
  return core::Status::Ok();
}

void BusNode::PublishFixes(const core::EngineOutput& output) {
  Impl& n = *impl_;
  if (output.fixes.empty() && output.events.empty()) return;
  core::EngineOutput part;
  auto flush = [&] {
    if (part.fixes.empty() && part.events.empty()) return;
    if (n.bus->PublishPlain(n.fix_subject, EncodeFixMessage(part)).ok()) {
      n.fix_messages_out.fetch_add(1, std::memory_order_relaxed);
    } else {
      n.fix_publish_errors.fetch_add(1, std::memory_order_relaxed);
    }
    part.fixes.clear();
    part.events.clear();
  };
  std::size_t bytes = 0;
  for (const core::Fix& f : output.fixes) {
    part.fixes.push_back(f);
    bytes += 256;  // about a fix's JSON
    if (bytes >= kFixMessageBytes) {
      flush();
      bytes = 0;
    }
  }
  part.events = output.events;
  flush();
}

std::string BusNode::HealthJson(bool* ok) const {
  const Impl& n = *impl_;
  const bool connected = n.bus->connected();
  std::map<int, std::string> errors;
  std::vector<int> owned;
  std::deque<std::string> losses;
  std::deque<Impl::Takeover> takeovers;
  std::string lease_error;
  int engines = 0;
  {
    std::lock_guard<std::mutex> lock(n.mu);
    errors = n.shard_errors;
    owned = n.owned_view;
    losses = n.lease_losses;
    takeovers = n.takeovers;
    lease_error = n.lease_error;
    engines = n.engines_seen;
  }
  // The store as the writer sees it (an engine commits every fix before its ack).
  db::StoreHealth store_health;
  if (n.Engines() && n.writer != nullptr) store_health = n.writer->health();
  *ok = connected;
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("role").String(RoleName(n.options.role));
  w.Key("id").String(n.node_id);
  w.Key("bus").BeginObject();
  w.Key("connected").Bool(connected).Key("url").String(n.bus->connected_url());
  w.Key("disconnects").Int(n.bus->disconnects()).EndObject();
  // The shards whose lease this node holds and which it consumes (a failing one is under lost).
  w.Key("shards").BeginArray();
  for (int k : owned) {
    if (errors.find(k) == errors.end()) w.Int(k);
  }
  w.EndArray();
  if (n.Engines()) {
    w.Key("engines").Int(engines);  // live engine nodes this one counts (itself included)
    // Shards this node took (at start, for balance, or from a node that died), newest last.
    w.Key("taken").BeginArray();
    for (const Impl::Takeover& t : takeovers) {
      w.BeginObject().Key("shard").Int(t.shard).Key("from").StringOrNull(t.from);
      w.Key("at").Number(t.at).Key("ready_s").Number(t.took_s).EndObject();
    }
    w.EndArray();
  }
  w.Key("lost").BeginArray();
  if (!connected) w.String("bus: not connected to any of " + n.options.uri);
  if (!store_health.ok) w.String("store: " + store_health.message);
  if (!lease_error.empty() && connected) w.String("leases: " + lease_error);
  for (const auto& [k, why] : errors) {
    w.String((k < 0 ? std::string("mqtt ingest") : "shard " + std::to_string(k)) + ": " + why);
  }
  for (const std::string& loss : losses) w.String(loss);
  w.EndArray().EndObject();
  return out;
}

std::string BusNode::MetricsText() const {
  const Impl& n = *impl_;
  std::string out;
  auto counter = [&out](const char* name, const char* help, const std::atomic<std::int64_t>& v) {
    AppendMetric(name, "counter", help, static_cast<double>(v.load(std::memory_order_relaxed)),
                 &out);
  };
  counter("rtls_bus_report_messages_published_total",
          "Report messages acked by JetStream (a body's reports of one shard each).", n.published);
  counter("rtls_bus_publish_errors_total", "Report publishes not acked (the body answered 503).",
          n.publish_errors);
  counter("rtls_bus_report_messages_consumed_total",
          "Report messages processed, committed and acked (engine).", n.consumed);
  counter("rtls_bus_report_messages_redelivered_total",
          "Report messages delivered more than once (engine).", n.redelivered);
  counter("rtls_bus_report_messages_bad_total", "Report messages that did not decode (dropped).",
          n.poison);
  counter("rtls_bus_ack_errors_total", "Acks that failed (the message comes again).", n.ack_errors);
  counter("rtls_bus_fix_messages_published_total", "Fix messages published (engine).",
          n.fix_messages_out);
  counter("rtls_bus_fix_publish_errors_total", "Fix messages not published (live feed gap).",
          n.fix_publish_errors);
  counter("rtls_bus_fix_messages_received_total", "Fix messages received (api).",
          n.fix_messages_in);
  counter("rtls_bus_fix_messages_bad_total", "Fix messages that did not decode (api).",
          n.fix_messages_bad);
  counter("rtls_mqtt_bodies_total", "MQTT bodies handled (rtls/<site>/reports).", n.mqtt_bodies);
  counter("rtls_mqtt_reports_rejected_total", "Reports rejected in MQTT bodies (logged).",
          n.mqtt_rejected);
  counter("rtls_mqtt_bodies_refused_total", "MQTT bodies refused whole, 4xx (logged, dropped).",
          n.mqtt_refused);
  counter("rtls_mqtt_bodies_retried_total", "MQTT bodies answered 503 (delivered again later).",
          n.mqtt_retried);
  counter("rtls_bus_leases_acquired_total", "Shard leases this engine took.", n.leases_acquired);
  counter("rtls_bus_leases_lost_total",
          "Shard leases lost (taken by another node, or not renewed in time).", n.leases_lost);
  counter("rtls_bus_leases_released_total", "Shard leases given back for balance.",
          n.leases_released);
  counter("rtls_bus_consumer_resets_total",
          "Shards taken with a previous holder's messages in flight (they come again at once).",
          n.consumer_resets);
  counter("rtls_bus_tags_resumed_total", "Tags whose track restarted from the store on a takeover.",
          n.tags_resumed);
  {
    std::lock_guard<std::mutex> lock(n.mu);
    AppendMetric("rtls_bus_shards_owned", "gauge", "Shards whose lease this engine holds.",
                 static_cast<double>(n.owned_view.size()), &out);
  }
  AppendMetric("rtls_bus_connected", "gauge", "1 while connected to a NATS server.",
               n.bus->connected() ? 1.0 : 0.0, &out);
  return out;
}

}  // namespace rtls::server
