// Fuzz target: the omlox hub API decoders (server/omlox_wire.h): a body is read as a provider, a
// trackable, a fence, one location, a location array and a WebSocket request. Each either decodes
// (and then re-encodes to JSON that parses, with closed rings and integer durations) or fails with
// an error naming a field; nothing crashes.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <vector>

#include "server/omlox_wire.h"

namespace {

namespace omlox = rtls::server::omlox;

void MustParse(const std::string& json) {
  if (nlohmann::json::parse(json, nullptr, false).is_discarded()) std::abort();
}

void MustName(const std::string& error) {
  if (error.empty() || error.find(": ") == std::string::npos) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view body(reinterpret_cast<const char*>(data), size);
  std::string error;
  omlox::Provider p;
  if (omlox::ParseProvider(body, &p, &error)) {
    MustParse(omlox::ObjectJson(p, omlox::WriteProvider));
  } else {
    MustName(error);
  }
  error.clear();
  omlox::Trackable t;
  if (omlox::ParseTrackable(body, &t, &error)) {
    if (t.geometry && t.geometry->ring.size() < 3) std::abort();
    MustParse(omlox::ObjectJson(t, omlox::WriteTrackable));
  } else {
    MustName(error);
  }
  error.clear();
  omlox::Fence f;
  if (omlox::ParseFence(body, &f, &error)) {
    const nlohmann::json j = nlohmann::json::parse(omlox::ObjectJson(f, omlox::WriteFence));
    if (!j.at("timeout").is_number_integer() || !j.at("exit_delay").is_number_integer())
      std::abort();
    if (f.polygon) {
      const auto& ring = j.at("region").at("coordinates").at(0);
      if (ring.size() < 4 || ring.front() != ring.back()) std::abort();
    }
  } else {
    MustName(error);
  }
  for (const bool array : {false, true}) {
    error.clear();
    std::vector<omlox::Location> locations;
    if (omlox::ParseLocations(body, array, &locations, &error)) {
      for (const omlox::Location& l : locations)
        MustParse(omlox::ObjectJson(l, omlox::WriteLocation));
    } else {
      MustName(error);
    }
  }
  error.clear();
  omlox::WsRequest request;
  int code = 0;
  if (!omlox::ParseWsRequest(body, &request, &code, &error)) {
    if (code < omlox::kUnknownEvent || code > omlox::kInvalidPayload) std::abort();
    MustName(error);
    MustParse(omlox::WsErrorJson(code, error));
  }
  return 0;
}
