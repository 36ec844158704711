// Fuzz target: the --bus URI (bus::ParseBusUri, bus/bus.h). A URI parses into 1..64 servers, each
// "nats://host:port" that parses again to itself, or is refused with a reason; bus::SubjectToken
// of the same bytes is never empty and holds only subject-safe characters.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include "bus/bus.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::vector<std::string> servers;
  std::string why;
  if (rtls::bus::ParseBusUri(text, &servers, &why)) {
    if (servers.empty() || servers.size() > 64) std::abort();
    for (const std::string& s : servers) {
      std::vector<std::string> again;
      if (!rtls::bus::ParseBusUri(s, &again, &why) || again.size() != 1 || again[0] != s) {
        std::abort();
      }
    }
  } else if (why.empty()) {
    std::abort();
  }
  const std::string token = rtls::bus::SubjectToken(text);
  if (token.empty()) std::abort();
  for (char c : token) {
    if (c == '.' || c == '*' || c == '>' || c == ' ' || c == '\0') std::abort();
  }
  (void)rtls::bus::ShardOf(text, 7);
  return 0;
}
