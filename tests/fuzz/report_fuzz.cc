// Fuzz target: the ingest codec. Every report of a body is either accepted or rejected with its
// index and a reason; nothing is lost or counted twice, and nothing crashes.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "core/site.h"
#include "server/codec.h"

namespace {

const rtls::core::Site& FuzzSite() {
  static const rtls::core::Site site = [] {
    rtls::core::Site s;
    s.name = "fuzz";
    s.bounds_max = rtls::core::Vec2(20, 10);
    for (int i = 0; i < 4; ++i) {
      s.anchors.push_back({"BS" + std::to_string(i + 1),
                           rtls::core::Vec3(10.0 * (i % 2), 5.0 * (i / 2), 3.0), 0.0});
    }
    return s;
  }();
  return site;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  // The first byte chooses the content type and whether a site is known.
  const bool ndjson = (data[0] & 1) != 0;
  rtls::server::DecodeContext context;
  context.site = (data[0] & 2) != 0 ? &FuzzSite() : nullptr;
  context.strict_tags = (data[0] & 4) != 0;
  const std::string_view body(reinterpret_cast<const char*>(data + 1), size - 1);
  const rtls::server::DecodeResult r = rtls::server::DecodeReports(body, ndjson, context);
  if (r.error != rtls::server::DecodeError::kNone) {
    if (r.message.empty()) std::abort();
    return 0;
  }
  if (r.measurements.size() + r.anchor_ranges.size() + r.rejected.size() != r.total) std::abort();
  for (const rtls::core::AnchorRangeReport& a : r.anchor_ranges) {
    if (a.ranges.empty()) std::abort();
    for (const rtls::core::Range& x : a.ranges) {
      if (x.anchor == a.anchor || !(x.d > 0.0)) std::abort();
    }
  }
  for (const rtls::server::RejectedReport& rej : r.rejected) {
    if (rej.error.empty() || rej.index >= r.total) std::abort();
  }
  return 0;
}
