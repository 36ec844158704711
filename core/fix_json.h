// The one JSON encoding of a Fix (CONTRACT.md section 3), shared by the server's REST and WebSocket
// answers and db/'s NDJSON export:
//   {"tag":"agv-1","t":1765600000.125,"x":12.31,"y":7.02,"z":0.6,"cov":[0.0009,0.0001,0.0011],
//    "zone":"Z1","anchors":5,"rejected":["BS4"],"residual":0.021,"source":"ranges","filtered":true}
// An item's fix (Fix::item_state set) ends with "item":{"state":"at_rest","level":2} (level null
// when none; docs/items.md).
// v1.1: a fix solved in 3D (its covariance has a z variance, cov(2, 2) > 0) carries
// "sigma_z" = sqrt(cov(2, 2)) right after "z"; a fix at a known height (z variance 0) has none.
// Numbers are the shortest text that reads back to the same double (std::to_chars), so t keeps its
// microseconds on 1.7e9: plain decimals for 1e-7 <= |v| < 1e17, exponent form outside; a
// non-finite number is written as null. "zone" is null when the fix is in
// no zone. A hand-written appender, not a DOM: it is on the hot path of the live feed and export.
#pragma once

#include <string>
#include <string_view>

#include "core/fix.h"

namespace rtls::core {

// True when the fix has a height of its own: cov(2, 2) a positive normal finite number.
bool HasSigmaZ(const Fix& fix);

// Appends the Fix's JSON object (no newline) to `out`.
void AppendFixJson(const Fix& fix, std::string* out);
std::string FixToJson(const Fix& fix);
// The `,"item":{...}` member of an item's fix (nothing for another tag's), as AppendFixJson writes
// it: for the other encoders of a Fix (the GeoJSON export's properties).
void AppendFixItemJson(const Fix& fix, std::string* out);

// Building blocks the encoders share: a JSON string with escapes, a number as described above.
void AppendJsonString(std::string_view s, std::string* out);
void AppendJsonNumber(double v, std::string* out);

}  // namespace rtls::core
