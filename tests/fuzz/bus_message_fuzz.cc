// Fuzz target: the bus messages between nodes (server/bus_node.h): a report message (first line
// "rtls1 <recv>", then NDJSON) and a fix message (Fix JSON lines and "E ..." zone events). What
// decodes re-encodes and decodes to the same values; nothing reads out of bounds or throws.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>
#include <vector>

#include "server/bus_node.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  double recv = 0.0;
  std::string_view body;
  if (rtls::server::DecodeReportMessage(text, &recv, &body)) {
    if (body.size() > text.size()) std::abort();
  }
  rtls::core::EngineOutput output;
  if (rtls::server::DecodeFixMessage(text, &output)) {
    rtls::core::EngineOutput again;
    if (!rtls::server::DecodeFixMessage(rtls::server::EncodeFixMessage(output), &again)) {
      std::abort();
    }
    if (again.fixes.size() != output.fixes.size() || again.events.size() != output.events.size()) {
      std::abort();
    }
    for (std::size_t i = 0; i < output.events.size(); ++i) {
      if (again.events[i].tag != output.events[i].tag ||
          again.events[i].enter != output.events[i].enter) {
        std::abort();
      }
    }
  }
  return 0;
}
