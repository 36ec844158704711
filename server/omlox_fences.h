// Entry and exit of providers in the fences created through the omlox API, with the omlox
// tolerances and delays (OMLOX.md section 6). Entry: a position inside the region (a polygon, or a
// circle of `radius` around a point). Exit, whichever deadline comes first, even without a new
// position (Expire):
//   timeout            no position for `timeout` ms;
//   tolerance_timeout  outside the region but within `exit_tolerance` m of it for this long;
//   exit_delay         beyond the tolerance, and no position bringing it back within this long.
// A position inside again cancels the pending exits. Each value is the provider's, else its
// trackable's, else the fence's; -1 means never. Deadlines run on the receive clock (`now`, s);
// the events' entry_time / exit_time are measurement time. Pure: no clock, no threads (the hub
// calls it under its lock).
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/types.h"
#include "server/omlox_model.h"

namespace rtls::server::omlox {

struct FenceRules {
  std::int64_t timeout = -1;  // ms; -1: never
  double exit_tolerance = 0.0;
  std::int64_t tolerance_timeout = 0;
  std::int64_t exit_delay = 0;
};
// The fence's rules overridden by the trackable's, then by the provider's (either may be null).
FenceRules ResolveRules(const Fence& fence, const Trackable* trackable, const Provider* provider);

// Distance of p outside the fence's region, m (<= 0 inside).
double OutsideDistance(const Fence& fence, const core::Vec2& p);

class FenceTracker {
 public:
  // A position `p` of `provider` (measurement time t, received at `now`) against `fence`.
  // `trackables`: the provider's (copied into the events).
  void Update(const Fence& fence, const FenceRules& rules, const std::string& provider,
              const std::vector<std::string>& trackables, const core::Vec2& p, double t, double now,
              std::vector<FenceEvent>* out);
  // The exits whose deadline has passed by `now`.
  void Expire(double now, std::vector<FenceEvent>* out);
  // Forgets the fences not in `ids` (deleted ones; no exit is sent for them).
  void Keep(const std::vector<std::string>& ids);
  std::size_t inside() const { return states_.size(); }

 private:
  struct State {
    FenceRules rules;
    std::string foreign_id;
    std::vector<std::string> trackables;
    double entry_t = 0.0;
    double last_t = 0.0;
    double last_now = 0.0;
    std::optional<double> band_since;    // now: outside, within the tolerance
    std::optional<double> beyond_since;  // now: beyond the tolerance
  };
  std::map<std::pair<std::string, std::string>, State> states_;  // (fence, provider) inside
};

}  // namespace rtls::server::omlox
