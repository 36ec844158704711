// A server node on the bus (CONTRACT.md section 0: `--bus nats://...`, `--role`; docs/cluster.md).
// One binary, four roles over one NATS JetStream:
//   ingest  every accepted report is published to rtls.<site>.shard.<k> (k = bus::ShardOf(tag),
//           so one tag's reports stay in order) and the 202 waits for JetStream's ack;
//   engine  holds leases on its share of the shards (NATS KV RTLS_LEASES, renewed every third of
//           bus.lease_ttl_s; the engines share the shards out evenly, and a dead one's expire and
//           are taken by the others, which restart those tags' tracks from the store first),
//           consumes them (durable pull consumers, explicit ack), runs the engine, writes the
//           fixes to the store, acks a message once its fixes are committed, and publishes the
//           fixes on rtls.<site>.fixes;
//   api     serves REST from the store and /ws/live (and /positions) from rtls.<site>.fixes;
//   all     engine and api in one process.
// Every role ingests through the bus when it has one (a report posted to any node goes to its
// shard's owner) and answers /healthz and /metrics. nats.h stays behind bus/bus.h.
//
// Thread safety: Publish and the health/metrics accessors from any thread; Start/Stop from one.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <string_view>

#include "core/engine.h"
#include "core/types.h"
#include "db/track_store.h"
#include "db/track_writer.h"
#include "server/codec.h"
#include "server/metrics.h"
#include "server/pipeline.h"
#include "server/settings.h"  // BusSettings

namespace rtls::server {

enum class Role { kAll, kIngest, kEngine, kApi };
// "all", "ingest", "engine", "api"; false for anything else.
bool ParseRole(std::string_view text, Role* role);
const char* RoleName(Role role);

struct BusNodeOptions {
  std::string uri;  // --bus
  Role role = Role::kAll;
  BusSettings settings;
  std::string node_name;  // in the NATS connection name; default "rtls-<role>-<pid>"
};

class BusNode {
 public:
  // Connects and ensures the streams; nothing runs yet (Run). `pipeline` and `metrics` must
  // outlive the node, `writer` too (engine roles: a message is acked once the writer committed
  // its fixes). `decode` is how an engine node decodes what ingest nodes checked (the same site
  // and limits).
  // `store` (engine roles; may be null): where a shard taken over reads each tag's latest fix.
  static core::Status Create(const BusNodeOptions& options, const core::Site& site,
                             Pipeline* pipeline, db::TrackWriter* writer, db::TrackStore* store,
                             DecodeContext decode, Metrics* metrics, std::unique_ptr<BusNode>* out);
  ~BusNode();  // Stop()
  BusNode(const BusNode&) = delete;
  BusNode& operator=(const BusNode&) = delete;

  // MQTT ingest (CONTRACT.md section 9): gateways publish bodies to rtls/<site>/reports (QoS 1)
  // through the nats-server's MQTT listener; the stream RTLS_MQTT keeps them, and the ingest roles
  // take them (one durable consumer that all ingest nodes share) through `handle` (the HTTP
  // ingest's own path: validated, published to the shards, counted), acking each body once
  // handled. A 503 leaves the body on the stream for later; a 4xx is logged, counted and dropped.
  // `handle` returns the HTTP status it would answer and sets its JSON reply. Before Run.
  using BodyHandler = std::function<int(std::string_view body, std::string* reply)>;
  void SetMqttHandler(BodyHandler handle);
  // Starts consuming: the engine roles' shards, the api role's fix subject (into
  // Pipeline::Observe). After the pipeline and the live hub are started.
  core::Status Run();
  // Stops consuming (engine: the messages fetched are processed and acked first) and
  // subscribing. Idempotent.
  void Stop();

  Role role() const;
  // Publishes one body's accepted reports (`raw`: each one's JSON text, in body order, with its
  // measurement) to their shards and waits for every ack. An error names the subject; part of
  // the body may then be on the bus (a client's retry of the same reports is de-duplicated by
  // the message id, the reports' hash, within the stream's duplicate window).
  core::Status Publish(const std::vector<core::Measurement>& measurements,
                       const std::vector<std::string>& raw, double recv);
  // The engine role's fix output: published on rtls.<site>.fixes (plain NATS, no storage: the
  // store has them). Called on the pipeline's worker thread.
  void PublishFixes(const core::EngineOutput& output);

  // {"role", "id", "bus": {"connected", "url", "disconnects"}, "shards": [the leases held],
  // "engines", "taken": [{"shard", "from", "at", "ready_s"}], "lost": [...]} for /healthz (docs/
  // cluster.md); `ok` false when the node cannot do its role now (no bus connection).
  std::string HealthJson(bool* ok) const;
  std::string MetricsText() const;

 private:
  BusNode();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The bus message of one shard's reports: a first line "rtls1 <recv>" (the receive time, s since
// the UNIX epoch, as the ingest node saw it), then one report's JSON a line.
std::string EncodeReportMessage(double recv, const std::vector<std::string_view>& reports);
// Splits a message into its receive time and its NDJSON body; false when it is not one.
bool DecodeReportMessage(std::string_view message, double* recv, std::string_view* body);
// The fix subject's message: one Fix JSON a line, and zone events as
// "E <tag> <zone> enter|exit <t>" lines.
std::string EncodeFixMessage(const core::EngineOutput& output);
bool DecodeFixMessage(std::string_view message, core::EngineOutput* output);

}  // namespace rtls::server
