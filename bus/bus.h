// The message bus between server nodes (CONTRACT.md section 0, `--bus nats://...`): NATS with
// JetStream behind a small interface, so that nothing above bus/ sees nats.h. What the server needs
// of it and no more: a connection to a list of servers, streams ensured at start, a publish that
// returns once JetStream has stored (and replicated) the message, durable pull consumers with
// explicit ack and redelivery, plain subjects for the live feed, and a key-value bucket with a TTL
// (shard leases).
//
// Thread safety: a Bus may be used from any thread (libnats connections are thread safe); one
// PullConsumer, one KeyValue from one thread at a time. A Message is acked from any thread.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/types.h"

namespace rtls::bus {

// Parses `--bus`: "nats://host:port[,host:port...]" (each element may repeat "nats://"). Fills
// `servers` with one "nats://host:port" each; false with `why` naming the bad element otherwise.
bool ParseBusUri(std::string_view uri, std::vector<std::string>* servers, std::string* why);

struct StreamOptions {
  std::string name;                   // [A-Za-z0-9_-]
  std::vector<std::string> subjects;  // may use the * and > wildcards
  int replicas = 1;                   // 3 on a 3-node cluster: a 202 survives one node's loss
  double max_age_s = 0.0;             // messages older than this are dropped; 0: kept
  double duplicate_window_s = 120.0;  // a publish with a message id seen this recently is a no-op
};

// One message delivered by a PullConsumer. Ack() tells JetStream it is done with (it is not
// delivered again); without an ack it is delivered again after the consumer's ack wait.
class Message {
 public:
  Message();
  ~Message();
  Message(Message&&) noexcept;
  Message& operator=(Message&&) noexcept;

  const std::string& subject() const;
  std::string_view data() const;
  std::uint64_t stream_sequence() const;  // the message's place in its stream
  std::uint64_t deliveries() const;       // 1 the first time, more on redelivery
  core::Status Ack();                     // waits for the server to confirm the ack
  // Sends the ack without waiting for the confirmation (one round trip saved a message; an ack
  // lost on the way only means the message comes again after the ack wait).
  core::Status AckAsync();
  core::Status Nak();  // deliver again now (to any consumer of it)

 private:
  friend class PullConsumer;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

class PullConsumer {
 public:
  ~PullConsumer();
  // Up to `max` messages, waiting at most `timeout_ms` for them; none on a timeout (not an error).
  core::Status Fetch(int max, int timeout_ms, std::vector<Message>* out);
  const std::string& durable() const;

 private:
  friend class Bus;
  PullConsumer();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// A plain (not JetStream) subscription: `handler` runs on a libnats thread for each message until
// the Subscription is destroyed.
class Subscription {
 public:
  ~Subscription();

 private:
  friend class Bus;
  Subscription();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct KvEntry {
  std::string value;
  std::uint64_t revision = 0;
};

// A JetStream key-value bucket. Keys are [A-Za-z0-9_-=.]; entries expire `ttl` after their last
// write (the bucket's TTL), which makes a key a lease that its holder must renew.
class KeyValue {
 public:
  ~KeyValue();
  // The entry, or nullopt when absent (never written, deleted or expired).
  std::optional<KvEntry> Get(const std::string& key, core::Status* status);
  // Writes `value` only if the key is absent (Create) or still at `revision` (Update); false with
  // an ok status when another writer won. The new revision goes to `revision_out`.
  bool Create(const std::string& key, std::string_view value, std::uint64_t* revision_out,
              core::Status* status);
  bool Update(const std::string& key, std::string_view value, std::uint64_t revision,
              std::uint64_t* revision_out, core::Status* status);
  core::Status Delete(const std::string& key);
  // Every key with a live entry (not deleted, not expired), each once, sorted.
  core::Status Keys(std::vector<std::string>* keys);

 private:
  friend class Bus;
  KeyValue();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Where a durable consumer stands (Bus::ConsumerInfo).
struct ConsumerState {
  bool exists = false;
  std::uint64_t ack_floor = 0;    // stream sequence up to which every message is acked
  std::uint64_t ack_pending = 0;  // delivered, not acked yet (in flight, or a dead holder's)
  std::uint64_t pending = 0;      // not delivered yet
};

struct BusOptions {
  std::string name = "rtls";  // the connection's name in the server's monitoring
  int connect_timeout_ms = 2000;
  int request_timeout_ms = 5000;  // JetStream API calls and publish acks
  int reconnect_wait_ms = 250;    // between attempts; reconnects forever
};

class Bus {
 public:
  // Connects to `uri` (ParseBusUri). An error names the URI and libnats' reason.
  static core::Status Connect(std::string_view uri, const BusOptions& options,
                              std::unique_ptr<Bus>* out);
  ~Bus();
  Bus(const Bus&) = delete;
  Bus& operator=(const Bus&) = delete;

  // Creates the stream, or updates it to these options when it exists.
  core::Status EnsureStream(const StreamOptions& options);
  // Publishes to JetStream and waits for its ack (stored on the stream's replicas). `msg_id` (may
  // be empty) makes a retry of the same message a no-op within the stream's duplicate window.
  core::Status Publish(const std::string& subject, std::string_view data,
                       const std::string& msg_id = "");
  // Plain NATS publish (no storage, no ack): the live feed.
  core::Status PublishPlain(const std::string& subject, std::string_view data);
  using Handler = std::function<void(std::string_view subject, std::string_view data)>;
  core::Status Subscribe(const std::string& subject, Handler handler,
                         std::unique_ptr<Subscription>* out);
  // A durable pull consumer on `stream` for `filter_subject`, explicit ack: a message not acked
  // within `ack_wait_s` is delivered again. Created, or bound when it exists (whatever its start).
  // `start_sequence` > 0: a consumer created here starts at that stream sequence (the first
  // message of `filter_subject` at or after it); 0: at the stream's first message.
  core::Status Consumer(const std::string& stream, const std::string& durable,
                        const std::string& filter_subject, double ack_wait_s,
                        std::unique_ptr<PullConsumer>* out, std::uint64_t start_sequence = 0);
  // The durable's state; `exists` false (and ok) when there is none.
  core::Status ConsumerInfo(const std::string& stream, const std::string& durable,
                            ConsumerState* out);
  // Deletes the durable (its unacked messages are no one's any more); ok when there is none.
  core::Status DeleteConsumer(const std::string& stream, const std::string& durable);
  // The bucket, created when absent, with `ttl_s` per entry (0: none) and `replicas`.
  core::Status OpenKeyValue(const std::string& bucket, double ttl_s, int replicas,
                            std::unique_ptr<KeyValue>* out);

  // Waits (at most `timeout_ms`) until the server has everything sent so far (async acks).
  core::Status Flush(int timeout_ms);

  bool connected() const;
  std::int64_t disconnects() const;  // since Connect
  std::string connected_url() const;

 private:
  Bus();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// A subject token from a free-form name (a site name): characters outside [A-Za-z0-9_-] become
// '_', so that "Hall 3.b" is one token, "Hall_3_b". Never empty ("_").
std::string SubjectToken(std::string_view name);

// Stable across processes, machines and versions (FNV-1a 64 of the tag's bytes) mod `shards`.
int ShardOf(std::string_view tag, int shards);

}  // namespace rtls::bus
