#include "server/bus_node.h"

#include <unistd.h>

#include <atomic>
#include <charconv>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <thread>
#include <utility>

#include "bus/bus.h"
#include "core/fix_json.h"
#include "db/track_chunk.h"
#include "server/json_writer.h"

namespace rtls::server {
namespace {

constexpr const char* kReportStream = "RTLS_REPORTS";
constexpr const char* kMqttStream = "RTLS_MQTT";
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
  BusNodeOptions options;
  std::string site_token;
  std::string fix_subject;
  std::unique_ptr<bus::Bus> bus;
  Pipeline* pipeline = nullptr;
  db::TrackWriter* writer = nullptr;
  DecodeContext decode;
  Metrics* metrics = nullptr;
  std::unique_ptr<bus::Subscription> fix_sub;
  std::vector<std::thread> shard_threads;
  std::atomic<bool> stopping{false};

  // What an engine node has lost (a shard whose consumer fails), for /healthz; under `mu`.
  mutable std::mutex mu;
  std::map<int, std::string> shard_errors;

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
  BusNode::BodyHandler mqtt_handler;
  std::thread mqtt_thread;

  bool Engines() const { return options.role == Role::kEngine || options.role == Role::kAll; }

  std::string ShardSubject(int shard) const {
    return "rtls." + site_token + ".shard." + std::to_string(shard);
  }

  void SetShardError(int shard, std::string why) {
    std::lock_guard<std::mutex> lock(mu);
    if (why.empty()) {
      shard_errors.erase(shard);
    } else {
      shard_errors[shard] = std::move(why);
    }
  }

  bool SleepUnlessStopping(std::chrono::milliseconds d) {
    const auto until = std::chrono::steady_clock::now() + d;
    while (!stopping.load() && std::chrono::steady_clock::now() < until) {
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return !stopping.load();
  }

  // One shard: fetch, decode, submit in order, wait until the fixes are committed, then ack. A
  // message is acked only after its fixes are in the store, so a crash before that redelivers it
  // (the store's upsert on (tag, t) keeps a redelivered fix once).
  void RunShard(int shard) {
    const std::string durable = "engine_" + site_token + "_" + std::to_string(shard);
    std::unique_ptr<bus::PullConsumer> consumer;
    DecodeContext context = decode;
    while (!stopping.load()) {
      if (!consumer) {
        const core::Status s = bus->Consumer(kReportStream, durable, ShardSubject(shard),
                                             options.settings.ack_wait_s, &consumer);
        if (!s.ok()) {
          SetShardError(shard, s.message());
          consumer.reset();
          if (!SleepUnlessStopping(std::chrono::milliseconds(500))) break;
          continue;
        }
        SetShardError(shard, "");
      }
      std::vector<bus::Message> messages;
      const core::Status fetched = consumer->Fetch(options.settings.fetch_batch, 250, &messages);
      if (!fetched.ok()) {
        SetShardError(shard, fetched.message());
        if (!SleepUnlessStopping(std::chrono::milliseconds(200))) break;
        continue;
      }
      SetShardError(shard, "");
      if (messages.empty()) continue;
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
              pipeline->Submit(decoded.measurements, recv,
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
        SetShardError(shard, "fixes not committed within half the ack wait; redelivery follows");
        continue;
      }
      for (bus::Message& m : messages) {
        if (m.Ack().ok()) {
          consumed.fetch_add(1, std::memory_order_relaxed);
        } else {
          ack_errors.fetch_add(1, std::memory_order_relaxed);
        }
      }
    }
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
                             Pipeline* pipeline, db::TrackWriter* writer, DecodeContext decode,
                             Metrics* metrics, std::unique_ptr<BusNode>* out) {
  std::unique_ptr<BusNode> node(new BusNode());
  Impl& n = *node->impl_;
  n.options = options;
  if (n.options.settings.shards < 1) return core::Status::Error("bus.shards: at least 1");
  n.site_token = bus::SubjectToken(site.name);
  n.fix_subject = "rtls." + n.site_token + ".fixes";
  n.pipeline = pipeline;
  n.writer = writer;
  n.decode = decode;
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
  if (n.Engines()) {
    for (int k = 0; k < n.options.settings.shards; ++k) {
      n.shard_threads.emplace_back([impl = &n, k] { impl->RunShard(k); });
    }
  }
  return core::Status::Ok();
}

void BusNode::Stop() {
  Impl& n = *impl_;
  n.stopping.store(true);
  for (std::thread& t : n.shard_threads) {
    if (t.joinable()) t.join();
  }
  n.shard_threads.clear();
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
  {
    std::lock_guard<std::mutex> lock(n.mu);
    errors = n.shard_errors;
  }
  *ok = connected;
  std::string out;
  JsonWriter w(&out);
  w.BeginObject().Key("role").String(RoleName(n.options.role));
  w.Key("bus").BeginObject();
  w.Key("connected").Bool(connected).Key("url").String(n.bus->connected_url());
  w.Key("disconnects").Int(n.bus->disconnects()).EndObject();
  w.Key("shards").BeginArray();
  if (n.Engines()) {
    for (int k = 0; k < n.options.settings.shards; ++k) {
      if (errors.find(k) == errors.end()) w.Int(k);  // (-1, the MQTT consumer, is no shard)
    }
  }
  w.EndArray();
  w.Key("lost").BeginArray();
  if (!connected) w.String("bus: not connected to any of " + n.options.uri);
  for (const auto& [k, why] : errors) {
    w.String((k < 0 ? std::string("mqtt ingest") : "shard " + std::to_string(k)) + ": " + why);
  }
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
  AppendMetric("rtls_bus_connected", "gauge", "1 while connected to a NATS server.",
               n.bus->connected() ? 1.0 : 0.0, &out);
  return out;
}

}  // namespace rtls::server
