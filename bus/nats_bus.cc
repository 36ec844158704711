// bus.h over libnats (the C client, Debian libnats-dev 3.4): the only file that includes nats.h.
#include <nats/nats.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <mutex>
#include <set>
#include <utility>

#include "bus/bus.h"

namespace rtls::bus {
namespace {

std::int64_t Nanos(double seconds) { return static_cast<std::int64_t>(seconds * 1e9); }

// libnats' status and its last error text (which names the server's reason), plus the JetStream
// error code when there is one.
core::Status NatsError(const std::string& what, natsStatus s,
                       jsErrCode jerr = static_cast<jsErrCode>(0)) {
  std::string message = what + ": " + natsStatus_GetText(s);
  natsStatus last = NATS_OK;
  const char* detail = nats_GetLastError(&last);
  if (detail != nullptr && *detail != '\0' && std::strcmp(detail, natsStatus_GetText(s)) != 0) {
    message += std::string(" (") + detail + ")";
  }
  if (jerr != 0) message += " [JetStream error " + std::to_string(static_cast<int>(jerr)) + "]";
  return core::Status::Error(message);
}

bool ValidHost(std::string_view host) {
  if (host.empty() || host.size() > 253) return false;
  for (char c : host) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '.' || c == '-' || c == '_';
    if (!ok) return false;
  }
  return true;
}

}  // namespace

bool ParseBusUri(std::string_view uri, std::vector<std::string>* servers, std::string* why) {
  servers->clear();
  if (uri.empty()) {
    *why = "expected nats://host:port[,host:port...], got an empty value";
    return false;
  }
  std::size_t start = 0;
  int index = 0;
  while (start <= uri.size()) {
    std::size_t comma = uri.find(',', start);
    if (comma == std::string_view::npos) comma = uri.size();
    std::string_view item = uri.substr(start, comma - start);
    const std::string where = "element " + std::to_string(index) + " \"" + std::string(item) + "\"";
    constexpr std::string_view kScheme = "nats://";
    if (item.substr(0, kScheme.size()) == kScheme) {
      item.remove_prefix(kScheme.size());
    } else if (index == 0) {
      *why = where + ": expected it to start with nats://";
      return false;
    } else if (item.find("://") != std::string_view::npos) {
      *why = where + ": only nats:// servers are supported";
      return false;
    }
    const std::size_t colon = item.rfind(':');
    if (colon == std::string_view::npos) {
      *why = where + ": expected host:port";
      return false;
    }
    const std::string_view host = item.substr(0, colon);
    const std::string_view port = item.substr(colon + 1);
    if (!ValidHost(host)) {
      *why = where + ": expected a host name or IPv4 address before the port";
      return false;
    }
    int value = 0;
    if (port.empty() || port.size() > 5) value = -1;
    for (char c : port) {
      if (value < 0) break;
      if (c < '0' || c > '9') {
        value = -1;
        break;
      }
      value = value * 10 + (c - '0');
    }
    if (value <= 0 || value > 65535) {
      *why = where + ": expected a port number 1..65535";
      return false;
    }
    servers->push_back("nats://" + std::string(host) + ":" + std::to_string(value));
    ++index;
    if (servers->size() > 64) {
      *why = "more than 64 servers";
      return false;
    }
    start = comma + 1;
    if (comma == uri.size()) break;
  }
  return true;
}

std::string SubjectToken(std::string_view name) {
  std::string out;
  for (char c : name) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                    c == '_' || c == '-';
    out.push_back(ok ? c : '_');
  }
  return out.empty() ? "_" : out;
}

int ShardOf(std::string_view tag, int shards) {
  std::uint64_t h = 14695981039346656037ull;
  for (unsigned char c : tag) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return shards <= 1 ? 0 : static_cast<int>(h % static_cast<std::uint64_t>(shards));
}

// ---------------------------------------------------------------------------------------------
struct Message::Impl {
  natsMsg* msg = nullptr;
  std::string subject;
  std::uint64_t seq = 0;
  std::uint64_t deliveries = 0;
  ~Impl() { natsMsg_Destroy(msg); }
};

Message::Message() : impl_(std::make_unique<Impl>()) {}
Message::~Message() = default;
Message::Message(Message&&) noexcept = default;
Message& Message::operator=(Message&&) noexcept = default;
const std::string& Message::subject() const { return impl_->subject; }
std::string_view Message::data() const {
  if (impl_->msg == nullptr) return {};
  return {natsMsg_GetData(impl_->msg), static_cast<std::size_t>(natsMsg_GetDataLength(impl_->msg))};
}
std::uint64_t Message::stream_sequence() const { return impl_->seq; }
std::uint64_t Message::deliveries() const { return impl_->deliveries; }
core::Status Message::Ack() {
  jsErrCode jerr = static_cast<jsErrCode>(0);
  const natsStatus s = natsMsg_AckSync(impl_->msg, nullptr, &jerr);
  return s == NATS_OK ? core::Status::Ok() : NatsError("ack of " + impl_->subject, s, jerr);
}
core::Status Message::AckAsync() {
  const natsStatus s = natsMsg_Ack(impl_->msg, nullptr);
  return s == NATS_OK ? core::Status::Ok() : NatsError("ack of " + impl_->subject, s);
}
core::Status Message::Nak() {
  const natsStatus s = natsMsg_Nak(impl_->msg, nullptr);
  return s == NATS_OK ? core::Status::Ok() : NatsError("nak of " + impl_->subject, s);
}

// ---------------------------------------------------------------------------------------------
struct PullConsumer::Impl {
  natsSubscription* sub = nullptr;
  std::string durable;
  ~Impl() { natsSubscription_Destroy(sub); }
};

PullConsumer::PullConsumer() : impl_(std::make_unique<Impl>()) {}
PullConsumer::~PullConsumer() = default;
const std::string& PullConsumer::durable() const { return impl_->durable; }

core::Status PullConsumer::Fetch(int max, int timeout_ms, std::vector<Message>* out) {
  natsMsgList list{};
  jsErrCode jerr = static_cast<jsErrCode>(0);
  const natsStatus s = natsSubscription_Fetch(&list, impl_->sub, max, timeout_ms, &jerr);
  if (s == NATS_TIMEOUT) return core::Status::Ok();
  if (s != NATS_OK) return NatsError("fetch from " + impl_->durable, s, jerr);
  for (int i = 0; i < list.Count; ++i) {
    Message m;
    m.impl_->msg = list.Msgs[i];
    list.Msgs[i] = nullptr;  // the Message owns it now
    const char* subject = natsMsg_GetSubject(m.impl_->msg);
    m.impl_->subject = subject != nullptr ? subject : "";
    jsMsgMetaData* meta = nullptr;
    if (natsMsg_GetMetaData(&meta, m.impl_->msg) == NATS_OK) {
      m.impl_->seq = meta->Sequence.Stream;
      m.impl_->deliveries = meta->NumDelivered;
      jsMsgMetaData_Destroy(meta);
    }
    out->push_back(std::move(m));
  }
  natsMsgList_Destroy(&list);
  return core::Status::Ok();
}

// ---------------------------------------------------------------------------------------------
struct Subscription::Impl {
  natsSubscription* sub = nullptr;
  Bus::Handler handler;
  ~Impl() {
    if (sub != nullptr) {
      // Drain: no new messages, and the handler is done with the last one before we go.
      if (natsSubscription_Drain(sub) == NATS_OK)
        natsSubscription_WaitForDrainCompletion(sub, 5000);
      natsSubscription_Destroy(sub);
    }
  }
  static void OnMessage(natsConnection*, natsSubscription*, natsMsg* msg, void* closure) {
    auto* self = static_cast<Impl*>(closure);
    const char* subject = natsMsg_GetSubject(msg);
    self->handler(subject != nullptr ? subject : "",
                  {natsMsg_GetData(msg), static_cast<std::size_t>(natsMsg_GetDataLength(msg))});
    natsMsg_Destroy(msg);
  }
};

Subscription::Subscription() : impl_(std::make_unique<Impl>()) {}
Subscription::~Subscription() = default;

// ---------------------------------------------------------------------------------------------
struct KeyValue::Impl {
  kvStore* kv = nullptr;
  ~Impl() { kvStore_Destroy(kv); }
};

KeyValue::KeyValue() : impl_(std::make_unique<Impl>()) {}
KeyValue::~KeyValue() = default;

std::optional<KvEntry> KeyValue::Get(const std::string& key, core::Status* status) {
  *status = core::Status::Ok();
  kvEntry* e = nullptr;
  const natsStatus s = kvStore_Get(&e, impl_->kv, key.c_str());
  if (s == NATS_NOT_FOUND) return std::nullopt;
  if (s != NATS_OK) {
    *status = NatsError("kv get " + key, s);
    return std::nullopt;
  }
  KvEntry out;
  out.value.assign(static_cast<const char*>(kvEntry_Value(e)),
                   static_cast<std::size_t>(kvEntry_ValueLen(e)));
  out.revision = kvEntry_Revision(e);
  kvEntry_Destroy(e);
  return out;
}

namespace {
// kvStore_Create/Update fail with "wrong last sequence" when another writer got there first.
bool LostRace(natsStatus s) {
  if (s == NATS_OK) return false;
  natsStatus last = NATS_OK;
  const char* detail = nats_GetLastError(&last);
  return detail != nullptr && std::strstr(detail, "wrong last sequence") != nullptr;
}
}  // namespace

bool KeyValue::Create(const std::string& key, std::string_view value, std::uint64_t* revision_out,
                      core::Status* status) {
  *status = core::Status::Ok();
  const natsStatus s = kvStore_Create(revision_out, impl_->kv, key.c_str(), value.data(),
                                      static_cast<int>(value.size()));
  if (s == NATS_OK) return true;
  if (!LostRace(s)) *status = NatsError("kv create " + key, s);
  return false;
}

bool KeyValue::Update(const std::string& key, std::string_view value, std::uint64_t revision,
                      std::uint64_t* revision_out, core::Status* status) {
  *status = core::Status::Ok();
  const natsStatus s = kvStore_Update(revision_out, impl_->kv, key.c_str(), value.data(),
                                      static_cast<int>(value.size()), revision);
  if (s == NATS_OK) return true;
  if (!LostRace(s)) *status = NatsError("kv update " + key, s);
  return false;
}

core::Status KeyValue::Delete(const std::string& key) {
  const natsStatus s = kvStore_Delete(impl_->kv, key.c_str());
  return s == NATS_OK ? core::Status::Ok() : NatsError("kv delete " + key, s);
}

core::Status KeyValue::Keys(std::vector<std::string>* keys) {
  keys->clear();
  kvKeysList list{};
  const natsStatus s = kvStore_Keys(&list, impl_->kv, nullptr);
  if (s == NATS_NOT_FOUND) return core::Status::Ok();  // no keys
  if (s != NATS_OK) return NatsError("kv keys", s);
  // Once each: the listing is a watch of the bucket, which can hand a key updated during it twice.
  std::set<std::string> unique;
  for (int i = 0; i < list.Count; ++i) {
    if (list.Keys[i] != nullptr) unique.insert(list.Keys[i]);
  }
  kvKeysList_Destroy(&list);
  keys->assign(unique.begin(), unique.end());
  return core::Status::Ok();
}

// ---------------------------------------------------------------------------------------------
struct Bus::Impl {
  // What libnats's callbacks touch. They run on libnats's own thread, and closing the connection
  // queues a disconnected and a closed callback that may run after natsConnection_Destroy has
  // returned (seen under ASan: a heap-use-after-free in OnDisconnected at exit), so this state is
  // freed only once the closed callback, the connection's last, has run.
  struct Callbacks {
    std::atomic<std::int64_t> disconnects{0};
    std::mutex mu;
    std::condition_variable cv;
    bool closed = false;
  };
  natsConnection* nc = nullptr;
  jsCtx* js = nullptr;
  BusOptions options;
  Callbacks* callbacks = new Callbacks;
  ~Impl() {
    jsCtx_Destroy(js);
    bool closed = true;
    if (nc != nullptr) {
      natsConnection_Close(nc);
      std::unique_lock<std::mutex> lock(callbacks->mu);
      closed = callbacks->cv.wait_for(lock, std::chrono::seconds(10),
                                      [this] { return callbacks->closed; });
      lock.unlock();
      natsConnection_Destroy(nc);
    }
    // No closed callback within 10 s: keep the few bytes rather than free them under a late one.
    if (closed) delete callbacks;
  }
  static void OnDisconnected(natsConnection*, void* closure) {
    static_cast<Callbacks*>(closure)->disconnects.fetch_add(1, std::memory_order_relaxed);
  }
  static void OnClosed(natsConnection*, void* closure) {
    auto* c = static_cast<Callbacks*>(closure);
    std::lock_guard<std::mutex> lock(c->mu);
    c->closed = true;
    c->cv.notify_all();
  }
};

Bus::Bus() : impl_(std::make_unique<Impl>()) {}
Bus::~Bus() = default;

core::Status Bus::Connect(std::string_view uri, const BusOptions& options,
                          std::unique_ptr<Bus>* out) {
  std::vector<std::string> servers;
  std::string why;
  if (!ParseBusUri(uri, &servers, &why)) return core::Status::Error("--bus: " + why);
  std::unique_ptr<Bus> bus(new Bus());
  bus->impl_->options = options;
  std::vector<const char*> urls;
  for (const std::string& s : servers) urls.push_back(s.c_str());
  natsOptions* opts = nullptr;
  natsStatus s = natsOptions_Create(&opts);
  if (s == NATS_OK) s = natsOptions_SetServers(opts, urls.data(), static_cast<int>(urls.size()));
  if (s == NATS_OK) s = natsOptions_SetName(opts, options.name.c_str());
  if (s == NATS_OK) s = natsOptions_SetTimeout(opts, options.connect_timeout_ms);
  if (s == NATS_OK) s = natsOptions_SetMaxReconnect(opts, -1);  // forever
  if (s == NATS_OK) s = natsOptions_SetReconnectWait(opts, options.reconnect_wait_ms);
  if (s == NATS_OK) s = natsOptions_SetNoRandomize(opts, false);
  if (s == NATS_OK)
    s = natsOptions_SetDisconnectedCB(opts, &Impl::OnDisconnected, bus->impl_->callbacks);
  if (s == NATS_OK) s = natsOptions_SetClosedCB(opts, &Impl::OnClosed, bus->impl_->callbacks);
  if (s == NATS_OK) s = natsConnection_Connect(&bus->impl_->nc, opts);
  natsOptions_Destroy(opts);
  if (s != NATS_OK) return NatsError("--bus " + std::string(uri) + ": connect", s);
  jsOptions jo;
  jsOptions_Init(&jo);
  jo.Wait = options.request_timeout_ms;
  s = natsConnection_JetStream(&bus->impl_->js, bus->impl_->nc, &jo);
  if (s != NATS_OK) return NatsError("--bus " + std::string(uri) + ": JetStream", s);
  *out = std::move(bus);
  return core::Status::Ok();
}

core::Status Bus::EnsureStream(const StreamOptions& options) {
  std::vector<const char*> subjects;
  for (const std::string& s : options.subjects) subjects.push_back(s.c_str());
  jsStreamConfig cfg;
  jsStreamConfig_Init(&cfg);
  cfg.Name = options.name.c_str();
  cfg.Subjects = subjects.data();
  cfg.SubjectsLen = static_cast<int>(subjects.size());
  cfg.Storage = js_FileStorage;
  cfg.Replicas = options.replicas;
  cfg.MaxAge = Nanos(options.max_age_s);
  cfg.Duplicates = Nanos(options.duplicate_window_s);
  jsStreamInfo* si = nullptr;
  jsErrCode jerr = static_cast<jsErrCode>(0);
  natsStatus s = js_GetStreamInfo(&si, impl_->js, options.name.c_str(), nullptr, &jerr);
  const bool exists = s == NATS_OK;
  if (exists && si != nullptr && si->Config != nullptr) {
    // Already as asked (another node made it): no update, which on a cluster is a round of the
    // stream's replicas for nothing (and nodes starting together would race with theirs).
    const jsStreamConfig* c = si->Config;
    bool same = c->Replicas == options.replicas && c->MaxAge == cfg.MaxAge &&
                c->Duplicates == cfg.Duplicates &&
                c->SubjectsLen == static_cast<int>(options.subjects.size());
    for (int i = 0; same && i < c->SubjectsLen; ++i) {
      same = c->Subjects[i] != nullptr &&
             options.subjects[static_cast<std::size_t>(i)] == c->Subjects[i];
    }
    if (same) {
      jsStreamInfo_Destroy(si);
      return core::Status::Ok();
    }
  }
  jsStreamInfo_Destroy(si);
  si = nullptr;
  if (!exists && s != NATS_NOT_FOUND && jerr != JSStreamNotFoundErr) {
    return NatsError("stream " + options.name + ": info", s, jerr);
  }
  jerr = static_cast<jsErrCode>(0);
  s = exists ? js_UpdateStream(&si, impl_->js, &cfg, nullptr, &jerr)
             : js_AddStream(&si, impl_->js, &cfg, nullptr, &jerr);
  jsStreamInfo_Destroy(si);
  if (s != NATS_OK)
    return NatsError("stream " + options.name + (exists ? ": update" : ": add"), s, jerr);
  return core::Status::Ok();
}

core::Status Bus::Publish(const std::string& subject, std::string_view data,
                          const std::string& msg_id) {
  jsPubOptions po;
  jsPubOptions_Init(&po);
  po.MaxWait = impl_->options.request_timeout_ms;
  if (!msg_id.empty()) po.MsgId = msg_id.c_str();
  jsPubAck* ack = nullptr;
  jsErrCode jerr = static_cast<jsErrCode>(0);
  const natsStatus s = js_Publish(&ack, impl_->js, subject.c_str(), data.data(),
                                  static_cast<int>(data.size()), &po, &jerr);
  jsPubAck_Destroy(ack);
  return s == NATS_OK ? core::Status::Ok() : NatsError("publish to " + subject, s, jerr);
}

core::Status Bus::PublishPlain(const std::string& subject, std::string_view data) {
  const natsStatus s = natsConnection_Publish(impl_->nc, subject.c_str(), data.data(),
                                              static_cast<int>(data.size()));
  return s == NATS_OK ? core::Status::Ok() : NatsError("publish to " + subject, s);
}

core::Status Bus::Subscribe(const std::string& subject, Handler handler,
                            std::unique_ptr<Subscription>* out) {
  std::unique_ptr<Subscription> sub(new Subscription());
  sub->impl_->handler = std::move(handler);
  const natsStatus s = natsConnection_Subscribe(&sub->impl_->sub, impl_->nc, subject.c_str(),
                                                &Subscription::Impl::OnMessage, sub->impl_.get());
  if (s != NATS_OK) return NatsError("subscribe to " + subject, s);
  // Live feeds can burst: no pending limit (the default drops beyond 65536 messages).
  natsSubscription_SetPendingLimits(sub->impl_->sub, -1, -1);
  *out = std::move(sub);
  return core::Status::Ok();
}

core::Status Bus::Consumer(const std::string& stream, const std::string& durable,
                           const std::string& filter_subject, double ack_wait_s,
                           std::unique_ptr<PullConsumer>* out, std::uint64_t start_sequence) {
  std::unique_ptr<PullConsumer> consumer(new PullConsumer());
  consumer->impl_->durable = durable;
  jsSubOptions so;
  jsSubOptions_Init(&so);
  so.Stream = stream.c_str();
  so.Config.AckPolicy = js_AckExplicit;
  so.Config.AckWait = Nanos(ack_wait_s);
  // The deliver policy is left unset (-1): a consumer created here starts at the stream's first
  // message (or at `start_sequence`), and binding to one created with another start passes
  // libnats' configuration check, which compares every field the caller sets.
  if (start_sequence > 0) {
    so.Config.DeliverPolicy = js_DeliverByStartSequence;
    so.Config.OptStartSeq = start_sequence;
  }
  so.Config.MaxAckPending = 20000;
  jsErrCode jerr = static_cast<jsErrCode>(0);
  const natsStatus s = js_PullSubscribe(&consumer->impl_->sub, impl_->js, filter_subject.c_str(),
                                        durable.c_str(), nullptr, &so, &jerr);
  if (s != NATS_OK) return NatsError("consumer " + durable + " on " + stream, s, jerr);
  *out = std::move(consumer);
  return core::Status::Ok();
}

core::Status Bus::ConsumerInfo(const std::string& stream, const std::string& durable,
                               ConsumerState* out) {
  *out = ConsumerState{};
  jsConsumerInfo* ci = nullptr;
  jsErrCode jerr = static_cast<jsErrCode>(0);
  const natsStatus s =
      js_GetConsumerInfo(&ci, impl_->js, stream.c_str(), durable.c_str(), nullptr, &jerr);
  if (s == NATS_NOT_FOUND || jerr == JSConsumerNotFoundErr) {
    jsConsumerInfo_Destroy(ci);
    return core::Status::Ok();
  }
  if (s != NATS_OK) return NatsError("consumer " + durable + " on " + stream + ": info", s, jerr);
  out->exists = true;
  out->ack_floor = ci->AckFloor.Stream;
  out->ack_pending = static_cast<std::uint64_t>(ci->NumAckPending);
  out->pending = static_cast<std::uint64_t>(ci->NumPending);
  jsConsumerInfo_Destroy(ci);
  return core::Status::Ok();
}

core::Status Bus::DeleteConsumer(const std::string& stream, const std::string& durable) {
  jsErrCode jerr = static_cast<jsErrCode>(0);
  const natsStatus s =
      js_DeleteConsumer(impl_->js, stream.c_str(), durable.c_str(), nullptr, &jerr);
  if (s == NATS_OK || s == NATS_NOT_FOUND || jerr == JSConsumerNotFoundErr) {
    return core::Status::Ok();
  }
  return NatsError("consumer " + durable + " on " + stream + ": delete", s, jerr);
}

core::Status Bus::OpenKeyValue(const std::string& bucket, double ttl_s, int replicas,
                               std::unique_ptr<KeyValue>* out) {
  std::unique_ptr<KeyValue> kv(new KeyValue());
  natsStatus s = js_KeyValue(&kv->impl_->kv, impl_->js, bucket.c_str());
  if (s != NATS_OK) {  // absent (libnats 3.4 answers NATS_NOT_FOUND or a JetStream error): create
    kvConfig cfg;
    kvConfig_Init(&cfg);
    cfg.Bucket = bucket.c_str();
    cfg.History = 1;
    cfg.TTL = Nanos(ttl_s);  // libnats 3.4 passes it on as the stream's MaxAge, in ns
    cfg.Replicas = replicas;
    s = js_CreateKeyValue(&kv->impl_->kv, impl_->js, &cfg);
  }
  if (s != NATS_OK) return NatsError("key-value bucket " + bucket, s);
  *out = std::move(kv);
  return core::Status::Ok();
}

core::Status Bus::Flush(int timeout_ms) {
  const natsStatus s = natsConnection_FlushTimeout(impl_->nc, timeout_ms);
  return s == NATS_OK ? core::Status::Ok() : NatsError("flush", s);
}

bool Bus::connected() const {
  return natsConnection_Status(impl_->nc) == NATS_CONN_STATUS_CONNECTED;
}
std::int64_t Bus::disconnects() const {
  return impl_->callbacks->disconnects.load(std::memory_order_relaxed);
}
std::string Bus::connected_url() const {
  char buf[256] = {0};
  if (natsConnection_GetConnectedUrl(impl_->nc, buf, sizeof(buf)) != NATS_OK) return "";
  return buf;
}

}  // namespace rtls::bus
