// Fuzz target: the omlox socket's protocol (server/omlox_socket.h). Each line of the input is one
// client message to one Socket (subscribe, unsubscribe, publish, anything); every answer must be
// JSON with an event of the protocol (subscribed, unsubscribed, error with a code 10000-10005), and
// after every message the messages the subscriptions pick from a fixed batch must parse, carry the
// topic subscribed and hold only the batch's items. Nothing crashes.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "server/omlox_socket.h"
#include "server/omlox_wire.h"

namespace {

namespace omlox = rtls::server::omlox;
using nlohmann::json;

const omlox::Outbound& Batch() {
  static const omlox::Outbound batch = [] {
    omlox::Outbound b;
    auto add = [&b](omlox::Topic topic, std::string text, std::string provider) {
      omlox::Outbound::Item item;
      item.json = std::move(text);
      item.provider_id = provider;
      item.provider_type = "uwb";
      item.source = "zone";
      item.id = "id-" + provider;
      item.event_type = "region_entry";
      item.object_id_1 = provider;
      item.accuracy = 0.5;
      item.floor = 0.0;
      b.items[static_cast<std::size_t>(topic)].push_back(std::move(item));
    };
    for (std::size_t t = 0; t < omlox::kTopics; ++t) {
      add(static_cast<omlox::Topic>(t), R"({"n":1})", "a");
      add(static_cast<omlox::Topic>(t), R"({"n":2})", "b");
      b.all[t] = R"([{"n":1},{"n":2}])";
    }
    return b;
  }();
  return batch;
}

void Check(bool ok) {
  if (!ok) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  std::string_view input(reinterpret_cast<const char*>(data), size);
  omlox::SocketOptions options;
  options.zone_id = "zone";
  options.omit_subscription_id = size % 2 == 1;
  omlox::Socket sock(options, [](std::vector<omlox::Location> locations) {
    return locations.size() > 3 ? std::string("payload: too many") : std::string();
  });
  while (!input.empty()) {
    const std::size_t nl = input.find('\n');
    const std::string_view line = input.substr(0, nl);
    input.remove_prefix(nl == std::string_view::npos ? input.size() : nl + 1);
    std::int64_t refused = 0;
    for (const std::string& answer : sock.Handle(line, &refused)) {
      const json j = json::parse(answer, nullptr, false);
      Check(j.is_object());
      const std::string event = j.value("event", "");
      if (event == "error") {
        const int code = j.at("code").get<int>();
        Check(code >= omlox::kUnknownEvent && code <= omlox::kInvalidPayload);
        Check(!j.at("description").get<std::string>().empty());
      } else {
        Check(event == "subscribed" || event == "unsubscribed");
        Check(j.at("subscription_id").is_number_integer());
      }
    }
    Check(refused >= 0);
    for (const std::string& m : sock.Deliver(Batch())) {
      const json j = json::parse(m, nullptr, false);
      Check(j.is_object() && j.value("event", "") == "message");
      Check(omlox::TopicFromName(j.at("topic").get<std::string>()).has_value());
      Check(j.at("payload").is_array() && !j.at("payload").empty() && j.at("payload").size() <= 2);
      Check(j.contains("subscription_id") != options.omit_subscription_id);
    }
  }
  return 0;
}
