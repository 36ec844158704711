// Fuzz target: the store's own byte formats (db/track_chunk.h), which a damaged or hostile file can
// hold: a chunk, a log row of fix records, a fix's JSON text. Every decoder either refuses or gives
// values that encode back to an input it accepts the same way; nothing reads out of bounds.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <string_view>

#include "core/fix_json.h"
#include "db/track_chunk.h"

namespace {

// A parsed text, formatted again, parses to the same text once more (a fixed point after one
// round).
void CheckJsonRoundTrip(std::string_view json) {
  rtls::core::Fix fix;
  if (!rtls::db::chunk::ParseFixJson(json, &fix)) return;
  const std::string again = rtls::core::FixToJson(fix);
  rtls::core::Fix fix2;
  if (!rtls::db::chunk::ParseFixJson(again, &fix2)) std::abort();
  if (rtls::core::FixToJson(fix2) != again) std::abort();
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view bytes(reinterpret_cast<const char*>(data), size);

  rtls::db::chunk::View view;
  if (view.Parse(bytes)) {
    double prev = 0;
    for (std::size_t i = 0; i < view.size(); ++i) {
      if (i > 0 && !(view.t(i) > prev)) std::abort();
      prev = view.t(i);
      CheckJsonRoundTrip(view.text(i));
    }
    if (view.size() > 0 && view.LowerBound(view.t(0)) != 0) std::abort();
  }

  std::string_view in = bytes;
  rtls::core::Fix fix;
  while (!in.empty() && rtls::db::chunk::ReadRecord(&in, &fix)) {
    std::string record;
    rtls::db::chunk::AppendRecord(fix, &record);
    std::string_view again(record);
    rtls::core::Fix fix2;
    if (!rtls::db::chunk::ReadRecord(&again, &fix2) || !again.empty()) std::abort();
    if (rtls::core::FixToJson(fix2) != rtls::core::FixToJson(fix)) std::abort();
  }

  CheckJsonRoundTrip(bytes);
  return 0;
}
