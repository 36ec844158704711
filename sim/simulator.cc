#include "sim/simulator.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <utility>

#include "core/site_geometry.h"
#include "sim/random.h"

namespace rtls::sim {
namespace {

using core::TagKind;
using core::Vec2;
using core::Vec3;

// Motion is integrated in steps of at most this (s) between two reports of a tag.
constexpr double kMaxMotionStep = 0.05;
// Speed an AGV slows to before turning into another aisle (m/s).
constexpr double kTurnSpeed = 0.4;

// A place where an AGV may change aisle: at arc length `s` of this aisle, onto `other` at
// `s_other`.
struct Junction {
  double s = 0.0;
  int other = 0;
  double s_other = 0.0;
};

// The aisles as a graph the AGVs drive on.
struct AisleNet {
  struct Lane {
    std::vector<Vec2> line;
    std::vector<double> cum;  // arc length at each vertex
    double length = 0.0;
    double width = 0.0;
    std::vector<Junction> junctions;  // sorted by s
  };
  std::vector<Lane> lanes;
  double total_length = 0.0;

  Vec2 PointAt(int lane, double s) const {
    const Lane& l = lanes[static_cast<size_t>(lane)];
    s = std::clamp(s, 0.0, l.length);
    size_t k = 0;
    while (k + 2 < l.line.size() && l.cum[k + 1] < s) ++k;
    const double len = l.cum[k + 1] - l.cum[k];
    const double u = len > 0.0 ? (s - l.cum[k]) / len : 0.0;
    return l.line[k] + u * (l.line[k + 1] - l.line[k]);
  }
};

AisleNet BuildNet(const core::Site& site) {
  AisleNet net;
  for (const core::Aisle& a : site.aisles) {
    AisleNet::Lane lane;
    lane.line = a.polyline;
    lane.width = a.width;
    lane.cum.push_back(0.0);
    for (size_t k = 1; k < a.polyline.size(); ++k) {
      lane.cum.push_back(lane.cum.back() + (a.polyline[k] - a.polyline[k - 1]).norm());
    }
    lane.length = lane.cum.back();
    net.total_length += lane.length;
    net.lanes.push_back(std::move(lane));
  }
  const int n = static_cast<int>(net.lanes.size());
  auto add = [&](int i, double s, int j, double sj) {
    auto& js = net.lanes[static_cast<size_t>(i)].junctions;
    for (const Junction& x : js) {
      if (x.other == j && std::abs(x.s - s) < 1.0) return;  // same junction found twice
    }
    js.push_back({s, j, sj});
  };
  for (int i = 0; i < n; ++i) {
    const auto& li = net.lanes[static_cast<size_t>(i)];
    for (int j = 0; j < n; ++j) {
      if (i == j) continue;
      const auto& lj = net.lanes[static_cast<size_t>(j)];
      // Crossings of the centre lines.
      for (size_t a = 0; a + 1 < li.line.size(); ++a) {
        for (size_t b = 0; b + 1 < lj.line.size(); ++b) {
          const Vec2 p = li.line[a];
          const Vec2 r = li.line[a + 1] - p;
          const Vec2 q = lj.line[b];
          const Vec2 sv = lj.line[b + 1] - q;
          const double den = r.x() * sv.y() - r.y() * sv.x();
          if (std::abs(den) < 1e-12) continue;
          const Vec2 qp = q - p;
          const double t = (qp.x() * sv.y() - qp.y() * sv.x()) / den;
          const double u = (qp.x() * r.y() - qp.y() * r.x()) / den;
          if (t < 0.0 || t > 1.0 || u < 0.0 || u > 1.0) continue;
          add(i, li.cum[a] + t * r.norm(), j, lj.cum[b] + u * sv.norm());
        }
      }
      // Lane j ending in (or near) lane i: a T junction.
      const double reach = 0.5 * (li.width + lj.width);
      for (int end = 0; end < 2; ++end) {
        const Vec2 e = end == 0 ? lj.line.front() : lj.line.back();
        core::Aisle ai;
        ai.polyline = li.line;
        ai.width = li.width;
        const core::LaneMatch m = core::ProjectOntoAisle(ai, e);
        if (std::abs(m.lateral) <= reach) {
          const double s_end = end == 0 ? 0.0 : lj.length;
          add(i, m.along, j, s_end);
          add(j, s_end, i, m.along);
        }
      }
    }
  }
  for (auto& lane : net.lanes) {
    std::sort(lane.junctions.begin(), lane.junctions.end(),
              [](const Junction& a, const Junction& b) { return a.s < b.s; });
  }
  return net;
}

// True when p is inside no shelf (with a margin) and inside the bounds.
bool FreeAt(const core::Site& site, const Vec2& p, double margin) {
  if (p.x() < site.bounds_min.x() || p.y() < site.bounds_min.y() || p.x() > site.bounds_max.x() ||
      p.y() > site.bounds_max.y()) {
    return false;
  }
  for (const core::Shelf& s : site.shelves) {
    if (core::SignedDistanceToPolygon(s.polygon, p) > -margin) return false;
  }
  return true;
}

Vec2 RandomFreePoint(const core::Site& site, Random* rng) {
  Vec2 p = Vec2::Zero();
  for (int tries = 0; tries < 200; ++tries) {
    p = Vec2(rng->Uniform(site.bounds_min.x(), site.bounds_max.x()),
             rng->Uniform(site.bounds_min.y(), site.bounds_max.y()));
    if (FreeAt(site, p, 0.3)) return p;
  }
  return p;
}

// A point just off one face of a random shelf (where an item sits), or a free point without
// shelves. *shelf (optional) gets the shelf's index, -1 for a free point.
Vec2 RandomShelfFace(const core::Site& site, Random* rng, int* shelf = nullptr) {
  if (shelf != nullptr) *shelf = -1;
  if (site.shelves.empty()) return RandomFreePoint(site, rng);
  for (int tries = 0; tries < 50; ++tries) {
    const int index = rng->Index(static_cast<int>(site.shelves.size()));
    const core::Shelf& s = site.shelves[static_cast<size_t>(index)];
    const size_t n = s.polygon.size();
    double perimeter = 0.0;
    for (size_t k = 0; k < n; ++k) perimeter += (s.polygon[(k + 1) % n] - s.polygon[k]).norm();
    double pick = rng->Uniform(0.0, perimeter);
    const double orient = core::PolygonSignedArea(s.polygon) >= 0.0 ? 1.0 : -1.0;
    for (size_t k = 0; k < n; ++k) {
      const Vec2 a = s.polygon[k];
      const Vec2 b = s.polygon[(k + 1) % n];
      const double len = (b - a).norm();
      if (pick > len && k + 1 < n) {
        pick -= len;
        continue;
      }
      if (len <= 0.0) break;
      const Vec2 dir = (b - a) / len;
      // Outward normal: right of the edge for a counter-clockwise polygon.
      const Vec2 normal = orient * Vec2(dir.y(), -dir.x());
      const Vec2 p = a + std::min(pick, len) * dir + 0.15 * normal;
      if (FreeAt(site, p, 0.05)) {
        if (shelf != nullptr) *shelf = index;
        return p;
      }
      break;
    }
  }
  return RandomFreePoint(site, rng);
}

}  // namespace

struct Simulator::Impl {
  enum class Motion { kStatic, kAgv, kPerson, kItem };

  struct Tag {
    std::string id;
    TagKind kind = TagKind::kUnknown;
    Motion motion = Motion::kStatic;
    double z = 1.0;
    double period = 0.1;
    double first_t = 0.0;
    long count = 0;         // reports so far (the next one is at first_t + count * period)
    double motion_t = 0.0;  // time the motion state is at
    Random rng;
    MeasurementModel model;
    // Kinematic state (2D; z is constant per tag).
    Vec2 pos = Vec2::Zero();
    Vec2 vel = Vec2::Zero();
    double speed = 0.0;
    double cruise = 1.0;
    double pause = 0.0;      // s left standing still
    std::vector<Vec2> path;  // points still to reach, in order (path[path_index] is next)
    size_t path_index = 0;
    double end_speed = 0.0;  // speed wanted at the end of the path
    double next_z = -1.0;    // item: the height it is set down at when its carry ends (< 0: same)
    // AGV planner state: the lane and arc length / direction at the end of the current path.
    int lane = -1;
    double lane_s = 0.0;
    int lane_dir = 1;
    bool stop_after = false;

    Tag(const core::Site* site, const core::LosIndex* los, const MeasureOptions& mo,
        std::uint64_t seed)
        : rng(seed), model(site, los, mo, MixSeed(seed + 1)) {}
  };

  core::Site site;
  SimOptions options;
  core::LosIndex los;
  AisleNet net;
  std::vector<Tag> tags;
  std::vector<TruthState> truth;
  std::vector<std::pair<double, int>> heap;  // (next report time, tag index), a min-heap
  double now = 0.0;
  double end = 0.0;

  static bool Later(const std::pair<double, int>& a, const std::pair<double, int>& b) {
    return a.first > b.first || (a.first == b.first && a.second > b.second);
  }

  Impl(const core::Site& s, SimOptions o) : site(s), options(std::move(o)), los(site) {
    if (!(options.rate_hz > 0.0)) options.rate_hz = 1.0;
    net = BuildNet(site);
    now = options.start_time;
    end = options.duration >= 0.0 ? options.start_time + options.duration
                                  : std::numeric_limits<double>::infinity();
    std::vector<std::string> ids = options.tags;
    if (ids.empty()) {
      for (const core::TagInfo& t : site.tags) ids.push_back(t.id);
    }
    tags.reserve(ids.size());
    for (const std::string& id : ids) AddTag(id);
    heap.reserve(tags.size());
    for (size_t i = 0; i < tags.size(); ++i)
      heap.emplace_back(tags[i].first_t, static_cast<int>(i));
    std::make_heap(heap.begin(), heap.end(), Later);
  }

  // An item's height on shelf `shelf` (MotionOptions::item_level_offset), or -1: keep its height.
  double LevelHeight(const core::TagInfo* info, int shelf, Random* rng) const {
    const double offset = options.motion.item_level_offset;
    if (offset < 0.0 || shelf < 0 || (info != nullptr && info->height)) return -1.0;
    const std::vector<double>& levels = site.shelves[static_cast<size_t>(shelf)].levels;
    if (levels.empty()) return -1.0;
    return levels[static_cast<size_t>(rng->Index(static_cast<int>(levels.size())))] + offset;
  }

  void AddTag(const std::string& id) {
    const core::TagInfo* info = site.FindTag(id);
    const std::uint64_t seed = MixSeed(options.seed) ^ HashId(id);
    tags.emplace_back(&site, &los, options.measure, seed);
    Tag& t = tags.back();
    t.id = id;
    t.kind = info != nullptr ? info->kind : TagKind::kPerson;
    t.z = info != nullptr && info->height ? *info->height : site.tag_height;
    double rate = options.rate_hz;
    switch (t.kind) {
      case TagKind::kAgv:
        t.motion = net.lanes.empty() ? Motion::kPerson : Motion::kAgv;
        break;
      case TagKind::kItem:
        t.motion = Motion::kItem;
        if (options.item_rate_hz > 0.0) rate = options.item_rate_hz;
        break;
      case TagKind::kReference:
        t.motion = Motion::kStatic;
        if (options.reference_rate_hz > 0.0) rate = options.reference_rate_hz;
        break;
      case TagKind::kPerson:
      case TagKind::kUnknown:
        t.motion = Motion::kPerson;
        break;
    }
    t.period = 1.0 / rate;
    t.first_t = options.start_time + t.rng.Uniform(0.0, t.period);
    t.motion_t = options.start_time;
    switch (t.motion) {
      case Motion::kStatic:
        if (info != nullptr && info->pos) {
          t.pos = Vec2(info->pos->x(), info->pos->y());
          t.z = info->pos->z();
        } else {
          t.pos = RandomFreePoint(site, &t.rng);
        }
        break;
      case Motion::kItem: {
        int shelf = -1;
        t.pos = RandomShelfFace(site, &t.rng, &shelf);
        const double z = LevelHeight(info, shelf, &t.rng);
        if (z >= 0.0) t.z = z;
        break;
      }
      case Motion::kPerson:
        t.pos = RandomFreePoint(site, &t.rng);
        break;
      case Motion::kAgv: {
        // A random place on the aisle net, weighted by length.
        double pick = t.rng.Uniform(0.0, net.total_length);
        t.lane = 0;
        for (size_t k = 0; k < net.lanes.size(); ++k) {
          if (pick <= net.lanes[k].length || k + 1 == net.lanes.size()) {
            t.lane = static_cast<int>(k);
            break;
          }
          pick -= net.lanes[k].length;
        }
        t.lane_s = std::clamp(pick, 0.0, net.lanes[static_cast<size_t>(t.lane)].length);
        t.lane_dir = t.rng.Chance(0.5) ? 1 : -1;
        t.pos = net.PointAt(t.lane, t.lane_s);
        t.cruise = t.rng.Uniform(options.motion.agv_min_speed, options.motion.agv_max_speed);
        break;
      }
    }
    TruthState ts;
    ts.tag = id;
    ts.kind = t.kind;
    ts.t = options.start_time;
    ts.pos = Vec3(t.pos.x(), t.pos.y(), t.z);
    truth.push_back(ts);
  }

  // --- Motion ---

  // Plans the next AGV leg from its lane state: along the lane to the next junction it takes or to
  // the lane's end, then (turning) onto the other lane, or a U-turn at a dead end.
  void PlanAgv(Tag& t) {
    const MotionOptions& mo = options.motion;
    const AisleNet::Lane& lane = net.lanes[static_cast<size_t>(t.lane)];
    const double s0 = t.lane_s;
    const int dir = t.lane_dir;
    const double s_end = dir > 0 ? lane.length : 0.0;
    t.path.clear();
    t.path_index = 0;
    // Candidate junctions ahead, in driving order.
    double s_stop = s_end;
    const Junction* take = nullptr;
    const int nj = static_cast<int>(lane.junctions.size());
    for (int k = 0; k < nj; ++k) {
      const Junction& j = lane.junctions[static_cast<size_t>(dir > 0 ? k : nj - 1 - k)];
      const double ahead = (j.s - s0) * dir;
      if (ahead < 1.0) continue;
      const bool at_end = std::abs(j.s - s_end) < 0.5 * lane.width + 0.5;
      if (at_end) break;  // end junctions are chosen below
      if (t.rng.Chance(mo.agv_turn_probability)) {
        take = &j;
        s_stop = j.s;
        break;
      }
    }
    if (take == nullptr) {
      // At the end: the junctions there, else a U-turn.
      int options_at_end = 0;
      for (const Junction& j : lane.junctions) {
        if (std::abs(j.s - s_end) < 0.5 * lane.width + 0.5 && (j.s - s0) * dir > -0.5)
          ++options_at_end;
      }
      if (options_at_end > 0) {
        int pick = t.rng.Index(options_at_end);
        for (const Junction& j : lane.junctions) {
          if (std::abs(j.s - s_end) < 0.5 * lane.width + 0.5 && (j.s - s0) * dir > -0.5) {
            if (pick-- == 0) {
              take = &j;
              s_stop = std::clamp(j.s, 0.0, lane.length);
              break;
            }
          }
        }
      }
    }
    // Centre-line vertices strictly between s0 and s_stop, then the stop point.
    const int nv = static_cast<int>(lane.line.size());
    for (int k = 0; k < nv; ++k) {
      const int v = dir > 0 ? k : nv - 1 - k;
      const double sv = lane.cum[static_cast<size_t>(v)];
      if ((sv - s0) * dir > 1e-6 && (s_stop - sv) * dir > 1e-6)
        t.path.push_back(lane.line[static_cast<size_t>(v)]);
    }
    t.path.push_back(net.PointAt(t.lane, s_stop));
    if (take != nullptr) {
      const AisleNet::Lane& other = net.lanes[static_cast<size_t>(take->other)];
      // Directions on the other lane with room to drive.
      const bool fwd = other.length - take->s_other > 2.0;
      const bool back = take->s_other > 2.0;
      int ndir = fwd && back ? (t.rng.Chance(0.5) ? 1 : -1) : (fwd ? 1 : (back ? -1 : 0));
      if (ndir == 0) ndir = take->s_other < 0.5 * other.length ? 1 : -1;
      t.path.push_back(net.PointAt(take->other, take->s_other));
      t.lane = take->other;
      t.lane_s = take->s_other;
      t.lane_dir = ndir;
      t.end_speed = kTurnSpeed;
    } else {
      t.lane_s = s_stop;
      t.lane_dir = -dir;  // dead end: U-turn
      t.end_speed = 0.0;
    }
    t.stop_after = t.rng.Chance(mo.agv_stop_probability);
    if (t.stop_after) t.end_speed = 0.0;
  }

  // The nearest lane to p (by |lateral|, within its length) and the arc length of p's projection.
  bool NearestNetPoint(const Vec2& p, int* lane, double* s) const {
    double best = std::numeric_limits<double>::infinity();
    for (size_t k = 0; k < net.lanes.size(); ++k) {
      core::Aisle a;
      a.polyline = net.lanes[k].line;
      a.width = net.lanes[k].width;
      const core::LaneMatch m = core::ProjectOntoAisle(a, p);
      const double d = (m.projected - p).norm();
      if (d < best) {
        best = d;
        *lane = static_cast<int>(k);
        *s = std::clamp(m.along, 0.0, net.lanes[k].length);
      }
    }
    return best < std::numeric_limits<double>::infinity();
  }

  // Appends the centre-line vertices of `lane` strictly between arc lengths s0 and s1, then s1's
  // point.
  void AlongLane(int lane, double s0, double s1, std::vector<Vec2>* path) const {
    const AisleNet::Lane& l = net.lanes[static_cast<size_t>(lane)];
    const int dir = s1 >= s0 ? 1 : -1;
    const int nv = static_cast<int>(l.line.size());
    for (int k = 0; k < nv; ++k) {
      const int v = dir > 0 ? k : nv - 1 - k;
      const double sv = l.cum[static_cast<size_t>(v)];
      if ((sv - s0) * dir > 1e-6 && (s1 - sv) * dir > 1e-6)
        path->push_back(l.line[static_cast<size_t>(v)]);
    }
    path->push_back(net.PointAt(lane, s1));
  }

  // An item is carried from `from` to `to` as a forklift would: out to the nearest aisle, along the
  // aisles (fewest changes of aisle), in to the shelf; straight when the floor between is clear.
  void CarryPath(const Vec2& from, const Vec2& to, std::vector<Vec2>* path) const {
    path->clear();
    const auto clear = [&](const Vec2& a, const Vec2& b) {
      return !los.Blocked(Vec3(a.x(), a.y(), 0.5), Vec3(b.x(), b.y(), 0.5));
    };
    int la = -1, lb = -1;
    double sa = 0.0, sb = 0.0;
    if (clear(from, to) || !NearestNetPoint(from, &la, &sa) || !NearestNetPoint(to, &lb, &sb)) {
      path->push_back(to);
      return;
    }
    // Breadth-first over the lanes; prev[lane] = (lane before, junction used).
    const int n = static_cast<int>(net.lanes.size());
    std::vector<int> prev(static_cast<size_t>(n), -2);
    std::vector<const Junction*> via(static_cast<size_t>(n), nullptr);
    std::vector<int> queue{la};
    prev[static_cast<size_t>(la)] = -1;
    for (size_t q = 0; q < queue.size() && prev[static_cast<size_t>(lb)] == -2; ++q) {
      const int cur = queue[q];
      for (const Junction& j : net.lanes[static_cast<size_t>(cur)].junctions) {
        if (prev[static_cast<size_t>(j.other)] != -2) continue;
        prev[static_cast<size_t>(j.other)] = cur;
        via[static_cast<size_t>(j.other)] = &j;
        queue.push_back(j.other);
      }
    }
    if (prev[static_cast<size_t>(lb)] == -2) {
      path->push_back(to);  // not connected: straight, as before
      return;
    }
    std::vector<int> lanes;
    for (int l = lb; l != -1; l = prev[static_cast<size_t>(l)]) lanes.push_back(l);
    std::reverse(lanes.begin(), lanes.end());
    path->push_back(net.PointAt(la, sa));
    double s = sa;
    for (size_t k = 1; k < lanes.size(); ++k) {
      const Junction* j = via[static_cast<size_t>(lanes[k])];
      AlongLane(lanes[k - 1], s, j->s, path);
      s = j->s_other;
    }
    AlongLane(lb, s, sb, path);
    path->push_back(to);
  }

  void PlanPerson(Tag& t) {
    t.path.clear();
    t.path_index = 0;
    for (int tries = 0; tries < 40; ++tries) {
      const Vec2 goal = RandomFreePoint(site, &t.rng);
      // Walk only where no shelf stands in the way (a straight line at ankle height).
      if (!los.Blocked(Vec3(t.pos.x(), t.pos.y(), 0.01), Vec3(goal.x(), goal.y(), 0.01))) {
        t.path.push_back(goal);
        break;
      }
    }
    // No goal in sight this time (deep in a pocket between racks): look around again in a second.
    if (t.path.empty()) t.pause = 1.0;
    t.cruise = t.rng.Uniform(options.motion.person_min_speed, options.motion.person_max_speed);
    t.end_speed = 0.0;
  }

  // Moves along t.path at the speed profile for dt; returns true when the path is finished.
  bool Follow(Tag& t, double dt, double accel) {
    double remaining = 0.0;
    Vec2 prev = t.pos;
    for (size_t k = t.path_index; k < t.path.size(); ++k) {
      remaining += (t.path[k] - prev).norm();
      prev = t.path[k];
    }
    // Brake so as to reach end_speed at the end of the path.
    const double allowed = std::sqrt(t.end_speed * t.end_speed + 2.0 * accel * remaining);
    const double target = std::min(t.cruise, allowed);
    if (t.speed < target) {
      t.speed = std::min(target, t.speed + accel * dt);
    } else {
      t.speed = std::max(target, t.speed - accel * dt);
    }
    t.speed = std::max(t.speed, std::min(0.05, remaining / dt));  // never creep forever
    double step = t.speed * dt;
    Vec2 dir = Vec2::Zero();
    while (t.path_index < t.path.size()) {
      const Vec2 d = t.path[t.path_index] - t.pos;
      const double len = d.norm();
      if (len <= step) {
        t.pos = t.path[t.path_index];
        if (len > 0.0) dir = d / len;
        step -= len;
        ++t.path_index;
        continue;
      }
      dir = d / len;
      t.pos += step * dir;
      break;
    }
    t.vel = t.speed * dir;
    return t.path_index >= t.path.size();
  }

  void Advance(Tag& t, double dt) {
    const MotionOptions& mo = options.motion;
    switch (t.motion) {
      case Motion::kStatic:
        t.vel.setZero();
        return;
      case Motion::kItem: {
        if (t.path_index < t.path.size()) {
          t.cruise = mo.item_carry_speed;
          if (Follow(t, dt, 1.0)) {
            if (t.next_z >= 0.0) t.z = t.next_z;
            t.next_z = -1.0;
            t.path.clear();
            t.path_index = 0;
            t.speed = 0.0;
            t.vel.setZero();
          }
          return;
        }
        t.vel.setZero();
        if (mo.item_move_rate > 0.0 && t.rng.Chance(1.0 - std::exp(-mo.item_move_rate * dt))) {
          int shelf = -1;
          const Vec2 to = RandomShelfFace(site, &t.rng, &shelf);
          t.next_z = LevelHeight(site.FindTag(t.id), shelf, &t.rng);
          CarryPath(t.pos, to, &t.path);
          t.path_index = 0;
          t.end_speed = 0.0;
        }
        return;
      }
      case Motion::kPerson:
      case Motion::kAgv: {
        if (t.pause > 0.0) {
          t.pause -= dt;
          t.speed = 0.0;
          t.vel.setZero();
          return;
        }
        if (t.path_index >= t.path.size()) {
          if (t.motion == Motion::kAgv) {
            PlanAgv(t);
          } else {
            PlanPerson(t);
            if (t.path.empty()) {
              t.speed = 0.0;
              t.vel.setZero();
              return;
            }
          }
        }
        const double accel = t.motion == Motion::kAgv ? mo.agv_accel : 1.0;
        if (Follow(t, dt, accel)) {
          if (t.motion == Motion::kAgv) {
            if (t.stop_after) {
              t.pause = t.rng.Uniform(mo.agv_stop_min, mo.agv_stop_max);
              t.speed = 0.0;
            }
            t.cruise = t.rng.Uniform(mo.agv_min_speed, mo.agv_max_speed);
          } else {
            t.pause = t.rng.Uniform(0.0, mo.person_pause_max);
            t.speed = 0.0;
          }
          t.path.clear();
          t.path_index = 0;
        }
        return;
      }
    }
  }

  void AdvanceTo(Tag& t, double time) {
    while (t.motion_t < time) {
      const double dt = std::min(kMaxMotionStep, time - t.motion_t);
      Advance(t, dt);
      t.motion_t += dt;
      if (time - t.motion_t < 1e-9) t.motion_t = time;
    }
  }

  void Step(double t_to, std::vector<SimReport>* out) {
    if (!(t_to > now)) return;
    now = t_to;
    const double limit = std::min(t_to, end);
    while (!heap.empty() && heap.front().first <= limit) {
      std::pop_heap(heap.begin(), heap.end(), Later);
      const auto [when, index] = heap.back();
      heap.pop_back();
      Tag& t = tags[static_cast<size_t>(index)];
      AdvanceTo(t, when);
      const Vec3 pos(t.pos.x(), t.pos.y(), t.z);
      const Vec3 vel(t.vel.x(), t.vel.y(), 0.0);
      t.model.Measure(t.id, pos, vel, when, static_cast<std::uint32_t>(t.count), out);
      TruthState& ts = truth[static_cast<size_t>(index)];
      ts.t = when;
      ts.pos = pos;
      ts.vel = vel;
      ts.moving = t.vel.squaredNorm() > 1e-6;
      ++t.count;
      heap.emplace_back(t.first_t + static_cast<double>(t.count) * t.period, index);
      std::push_heap(heap.begin(), heap.end(), Later);
    }
  }
};

Simulator::Simulator(const core::Site& site, SimOptions options)
    : impl_(std::make_unique<Impl>(site, std::move(options))) {}
Simulator::~Simulator() = default;
Simulator::Simulator(Simulator&&) noexcept = default;
Simulator& Simulator::operator=(Simulator&&) noexcept = default;

void Simulator::Step(double t, std::vector<SimReport>* out) { impl_->Step(t, out); }
const std::vector<TruthState>& Simulator::truth() const { return impl_->truth; }
double Simulator::now() const { return impl_->now; }
const core::Site& Simulator::site() const { return impl_->site; }
const SimOptions& Simulator::options() const { return impl_->options; }

void AddSyntheticTags(core::Site* site, TagKind kind, int count, const std::string& prefix,
                      std::uint64_t seed) {
  Random rng(MixSeed(seed) ^ HashId(prefix));
  site->tags.reserve(site->tags.size() + static_cast<size_t>(std::max(count, 0)));
  for (int i = 0; i < count; ++i) {
    char num[16];
    std::snprintf(num, sizeof num, "%05d", i + 1);
    core::TagInfo tag;
    tag.id = prefix + num;
    tag.kind = kind;
    if (kind == TagKind::kReference) {
      const Vec2 p = RandomFreePoint(*site, &rng);
      tag.pos = Vec3(p.x(), p.y(), site->tag_height);
    }
    site->tags.push_back(std::move(tag));
  }
}

}  // namespace rtls::sim
