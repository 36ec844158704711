// Proximity between AGVs and people (issue #16): a pair of one AGV and one person is "close" from
// the first fix that puts them nearer than `distance`, and stays close until they are farther than
// `distance + hysteresis` or one of the two has had no fix for `timeout` s (so a person walking
// along the edge of the distance raises one event, not one per fix).
//
// The other tag's position at the time of a fix is extrapolated from its last fix and velocity
// (constant velocity, at most `timeout` s), so two tags that report at different instants are
// compared at one time. The predicted time to contact is when, at the current relative velocity,
// the distance between the two would fall to `contact_distance`:
//   r(s) = r + v s,  |r(s)| = c  =>  s = (-(r.v) - sqrt((r.v)^2 - |v|^2 (|r|^2 - c^2))) / |v|^2,
// defined while they approach (r.v < 0) and the closest approach |r x v| / |v| is within c; 0 when
// they are within c already. Pure: time comes in with every call, no clock, no threads.
#pragma once

#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "core/site.h"
#include "core/types.h"

namespace rtls::core {

struct ProximityOptions {
  double distance = 0.0;          // m; 0: proximity off
  double hysteresis = 0.5;        // m: released beyond distance + hysteresis
  double contact_distance = 0.5;  // m: what "contact" means for the time to contact
  double timeout = 2.0;           // s without a fix of either tag: released
  // Valid() names the field: "proximity.distance: ...".
  bool Valid(std::string* why) const;
};

enum class ProximityPhase { kStart, kOngoing, kEnd };
// "start", "ongoing", "end".
const char* ProximityPhaseName(ProximityPhase phase);

struct ProximityEvent {
  std::string agv;
  std::string person;
  ProximityPhase phase = ProximityPhase::kStart;
  double t = 0.0;         // the fix time that raised it, s
  double distance = 0.0;  // m, between the two at t
  Vec2 agv_pos = Vec2::Zero();
  Vec2 person_pos = Vec2::Zero();
  std::optional<double> time_to_contact;  // s; none when they are not approaching contact
  double start_time = 0.0;                // when the pair became close
  bool person_triggered = false;          // the person's fix raised it (else the AGV's)
};

// The time to contact of two points at relative position `r` (other - self) and relative velocity
// `v`, for a contact distance `c` (see the header comment); nullopt when there is none.
std::optional<double> TimeToContact(const Vec2& r, const Vec2& v, double c);

// Not thread safe (the engine's worker owns it).
class ProximityMonitor {
 public:
  explicit ProximityMonitor(ProximityOptions options = {});

  bool enabled() const { return options_.distance > 0.0; }
  const ProximityOptions& options() const { return options_; }

  // A fix of `tag` (its kind decides whether it takes part: agv and person only) at time `t`,
  // position `pos` and velocity `vel` (m/s; zero when unknown). Appends the events it raises.
  void Update(const std::string& tag, TagKind kind, double t, const Vec2& pos, const Vec2& vel,
              std::vector<ProximityEvent>* out);

  std::size_t active_pairs() const { return active_.size(); }

 private:
  struct Track {
    TagKind kind = TagKind::kUnknown;
    double t = 0.0;
    Vec2 pos = Vec2::Zero();
    Vec2 vel = Vec2::Zero();
    Vec2 At(double when, double max_dt) const;
  };
  struct Pair {
    double start_time = 0.0;
  };
  void Release(const std::string& agv, const std::string& person, double t, double distance,
               const Vec2& agv_pos, const Vec2& person_pos, std::vector<ProximityEvent>* out);

  ProximityOptions options_;
  std::map<std::string, Track> tracks_;                         // agv and person tags only
  std::map<std::pair<std::string, std::string>, Pair> active_;  // (agv, person)
};

}  // namespace rtls::core
