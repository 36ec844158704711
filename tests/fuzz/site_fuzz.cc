// Fuzz target: the site file parser. Any input either parses or is refused with a message; what
// parses survives the round trip through SiteToJson.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "core/site.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  rtls::core::Site site;
  const rtls::core::Status st = rtls::core::ParseSite(text, &site);
  if (!st.ok()) {
    if (st.message().empty()) std::abort();  // a refusal always says why
    return 0;
  }
  rtls::core::Site again;
  if (!rtls::core::ParseSite(rtls::core::SiteToJson(site), &again).ok()) std::abort();
  if (again.anchors.size() != site.anchors.size() || again.tags.size() != site.tags.size()) {
    std::abort();
  }
  return 0;
}
