// A static item's latest estimate (CONTRACT.md `item`): what core::ItemEstimator
// (core/item_estimator.h) gives, the engine serves, and server/item_records.h copies to and from
// the store.
#pragma once

#include <optional>
#include <string>

#include "core/types.h"

namespace rtls::core {

struct ItemEstimate {
  Vec3 pos = Vec3::Zero();
  double sigma = 0.0;  // m, horizontal 1-sigma (sqrt of the covariance's mean eigenvalue)
  double since = 0.0;  // s, start of the current dwell
  std::string shelf;   // "" when none is near
  std::string zone;    // "" when none
  // CONTRACT v1.1: "settling" | "at_rest" | "moving", and the shelf level index from the floor
  // (nullopt: no shelf, or the shelf lists no levels).
  std::string state = "at_rest";
  std::optional<int> level;
};

}  // namespace rtls::core
