#include "core/proximity.h"

#include <algorithm>
#include <cmath>

namespace rtls::core {

bool ProximityOptions::Valid(std::string* why) const {
  auto bad = [why](const char* field, const char* what) {
    *why = std::string("proximity.") + field + ": " + what;
    return false;
  };
  if (!std::isfinite(distance) || distance < 0.0) return bad("distance", "expected >= 0 m");
  if (!std::isfinite(hysteresis) || hysteresis < 0.0) return bad("hysteresis", "expected >= 0 m");
  if (!std::isfinite(contact_distance) || contact_distance < 0.0)
    return bad("contact_distance", "expected >= 0 m");
  if (!std::isfinite(timeout) || timeout <= 0.0) return bad("timeout", "expected > 0 s");
  return true;
}

const char* ProximityPhaseName(ProximityPhase phase) {
  switch (phase) {
    case ProximityPhase::kStart:
      return "start";
    case ProximityPhase::kOngoing:
      return "ongoing";
    case ProximityPhase::kEnd:
      return "end";
  }
  return "start";
}

std::optional<double> TimeToContact(const Vec2& r, const Vec2& v, double c) {
  const double rr = r.squaredNorm();
  if (rr <= c * c) return 0.0;
  const double vv = v.squaredNorm();
  const double rv = r.dot(v);
  if (vv < 1e-12 || rv >= 0.0) return std::nullopt;  // not approaching
  const double disc = rv * rv - vv * (rr - c * c);
  if (disc < 0.0) return std::nullopt;  // the closest approach stays beyond c
  return (-rv - std::sqrt(disc)) / vv;
}

ProximityMonitor::ProximityMonitor(ProximityOptions options) : options_(options) {}

Vec2 ProximityMonitor::Track::At(double when, double max_dt) const {
  const double dt = std::clamp(when - t, -max_dt, max_dt);
  return pos + vel * dt;
}

void ProximityMonitor::Release(const std::string& agv, const std::string& person, double t,
                               double distance, const Vec2& agv_pos, const Vec2& person_pos,
                               std::vector<ProximityEvent>* out) {
  auto it = active_.find({agv, person});
  if (it == active_.end()) return;
  ProximityEvent e;
  e.agv = agv;
  e.person = person;
  e.phase = ProximityPhase::kEnd;
  e.t = t;
  e.distance = distance;
  e.agv_pos = agv_pos;
  e.person_pos = person_pos;
  e.start_time = it->second.start_time;
  out->push_back(std::move(e));
  active_.erase(it);
}

void ProximityMonitor::Update(const std::string& tag, TagKind kind, double t, const Vec2& pos,
                              const Vec2& vel, std::vector<ProximityEvent>* out) {
  if (!enabled() || (kind != TagKind::kAgv && kind != TagKind::kPerson)) return;
  Track& self = tracks_[tag];
  self.kind = kind;
  self.t = std::max(self.t, t);
  self.pos = pos;
  self.vel = vel;
  // Pairs of which one tag has gone silent: released at the last time both were seen.
  for (auto it = active_.begin(); it != active_.end();) {
    const Track& a = tracks_[it->first.first];
    const Track& p = tracks_[it->first.second];
    auto next = std::next(it);
    if (t - std::min(a.t, p.t) > options_.timeout) {
      const double at = std::min(a.t, p.t);
      Release(it->first.first, it->first.second, at, (a.At(at, 0) - p.At(at, 0)).norm(), a.pos,
              p.pos, out);
    }
    it = next;
  }
  const double release = options_.distance + options_.hysteresis;
  const TagKind other_kind = kind == TagKind::kAgv ? TagKind::kPerson : TagKind::kAgv;
  for (const auto& [id, other] : tracks_) {
    if (other.kind != other_kind || t - other.t > options_.timeout) continue;
    const Vec2 other_pos = other.At(t, options_.timeout);
    const Vec2 r = other_pos - pos;  // from this tag to the other
    const double d = r.norm();
    const bool agv_first = kind == TagKind::kAgv;
    const std::string& agv = agv_first ? tag : id;
    const std::string& person = agv_first ? id : tag;
    const Vec2& agv_pos = agv_first ? pos : other_pos;
    const Vec2& person_pos = agv_first ? other_pos : pos;
    auto it = active_.find({agv, person});
    if (it != active_.end() && d > release) {
      Release(agv, person, t, d, agv_pos, person_pos, out);
      continue;
    }
    if (it == active_.end() && d >= options_.distance) continue;
    ProximityEvent e;
    e.agv = agv;
    e.person = person;
    e.person_triggered = !agv_first;
    e.t = t;
    e.distance = d;
    e.agv_pos = agv_pos;
    e.person_pos = person_pos;
    e.time_to_contact = TimeToContact(r, other.vel - vel, options_.contact_distance);
    if (it == active_.end()) {
      e.phase = ProximityPhase::kStart;
      e.start_time = t;
      active_[{agv, person}].start_time = t;
    } else {
      e.phase = ProximityPhase::kOngoing;
      e.start_time = it->second.start_time;
    }
    out->push_back(std::move(e));
  }
}

}  // namespace rtls::core
