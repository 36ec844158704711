#include "server/omlox_fences.h"

#include <algorithm>
#include <set>

#include "core/site_geometry.h"
#include "server/omlox_wire.h"

namespace rtls::server::omlox {

FenceRules ResolveRules(const Fence& fence, const Trackable* trackable, const Provider* provider) {
  FenceRules r;
  r.timeout = fence.timeout;
  r.exit_tolerance = fence.exit_tolerance;
  r.tolerance_timeout = fence.tolerance_timeout;
  r.exit_delay = fence.exit_delay;
  auto apply = [&r](const auto& o) {
    if (o.fence_timeout) r.timeout = *o.fence_timeout;
    if (o.exit_tolerance) r.exit_tolerance = *o.exit_tolerance;
    if (o.tolerance_timeout) r.tolerance_timeout = *o.tolerance_timeout;
    if (o.exit_delay) r.exit_delay = *o.exit_delay;
  };
  if (trackable != nullptr) apply(*trackable);
  if (provider != nullptr) apply(*provider);
  return r;
}

double OutsideDistance(const Fence& fence, const core::Vec2& p) {
  if (fence.polygon) return -core::SignedDistanceToPolygon(fence.polygon->ring, p);
  if (fence.point) return (p - *fence.point).norm() - fence.radius.value_or(0.0);
  return core::kInfiniteDistance;
}

void FenceTracker::Update(const Fence& fence, const FenceRules& rules, const std::string& provider,
                          const std::vector<std::string>& trackables, const core::Vec2& p, double t,
                          double now, std::vector<FenceEvent>* out) {
  const double d = OutsideDistance(fence, p);
  const auto key = std::make_pair(fence.id, provider);
  auto it = states_.find(key);
  if (it == states_.end()) {
    if (d > 0.0) return;  // outside and not in: nothing
    State s;
    s.foreign_id = fence.foreign_id;
    s.entry_t = t;
    it = states_.emplace(key, std::move(s)).first;
    FenceEvent e;
    e.id = NewUuid();
    e.fence_id = fence.id;
    e.event_type = "region_entry";
    e.provider_id = provider;
    e.trackables = trackables;
    e.foreign_id = fence.foreign_id;
    e.entry_time = t;
    out->push_back(std::move(e));
  }
  State& s = it->second;
  s.rules = rules;
  s.trackables = trackables;
  s.last_t = t;
  s.last_now = now;
  if (d <= 0.0) {
    s.band_since.reset();
    s.beyond_since.reset();
  } else if (d <= rules.exit_tolerance) {
    s.beyond_since.reset();
    if (!s.band_since) s.band_since = now;
  } else {
    s.band_since.reset();
    if (!s.beyond_since) s.beyond_since = now;
  }
}

void FenceTracker::Expire(double now, std::vector<FenceEvent>* out) {
  for (auto it = states_.begin(); it != states_.end();) {
    const State& s = it->second;
    std::optional<double> due;
    auto consider = [&due](std::optional<double> since, std::int64_t ms) {
      if (!since || ms < 0) return;
      const double at = *since + static_cast<double>(ms) / 1000.0;
      due = due ? std::min(*due, at) : at;
    };
    consider(s.last_now, s.rules.timeout);
    consider(s.band_since, s.rules.tolerance_timeout);
    consider(s.beyond_since, s.rules.exit_delay);
    if (!due || *due > now) {
      ++it;
      continue;
    }
    FenceEvent e;
    e.id = NewUuid();
    e.fence_id = it->first.first;
    e.event_type = "region_exit";
    e.provider_id = it->first.second;
    e.trackables = s.trackables;
    e.foreign_id = s.foreign_id;
    e.entry_time = s.entry_t;
    e.exit_time = s.last_t + std::max(0.0, *due - s.last_now);
    out->push_back(std::move(e));
    it = states_.erase(it);
  }
}

void FenceTracker::Keep(const std::vector<std::string>& ids) {
  const std::set<std::string> keep(ids.begin(), ids.end());
  for (auto it = states_.begin(); it != states_.end();) {
    it = keep.count(it->first.first) == 0 ? states_.erase(it) : std::next(it);
  }
}

}  // namespace rtls::server::omlox
