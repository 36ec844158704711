// A position fix: what the Engine produces for a tag at one time, the one struct every layer shares
// (CONTRACT.md section 3, "A Fix"). db/ stores it, server/ encodes it, tools/ evaluate it.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "core/types.h"

namespace rtls::core {

enum class FixSource { kRanges, kTwr, kTdoa, kPosition };

// "ranges", "twr", "tdoa", "position" (a pushed position, PositionReport): the names the contract
// uses for `source`.
const char* FixSourceName(FixSource source);

struct Fix {
  std::string tag;
  double t = 0.0;           // measurement time, s since the UNIX epoch
  Vec3 pos = Vec3::Zero();  // site frame, metres
  // Position covariance, m^2: the contract exposes xx, xy, yy, and sqrt(zz) as "sigma_z" for a fix
  // solved in 3D; zz is 0 for a fix at a known height.
  Mat3 cov = Mat3::Zero();
  std::string zone;                   // id of the zone the fix is in, "" when none
  int anchors = 0;                    // anchors used in the solution
  std::vector<std::string> rejected;  // anchors dropped as outliers
  double residual = 0.0;              // RMS of the used measurements' residuals, metres
  FixSource source = FixSource::kRanges;
  bool filtered = false;  // true when the tracker (not the single-epoch solver) produced it
  // Items only (v1.1 extension, docs/items.md): the item's state when the fix was made,
  // "settling" | "at_rest" | "moving" ("" on any other tag's fix: no `item` in its JSON), and the
  // shelf level it stood on (nullopt: none). Stored with the fix, so every read of it carries them.
  std::string item_state;
  std::optional<int> item_level;
};

}  // namespace rtls::core
