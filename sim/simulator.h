// The simulator: a Site's tags moving (AGVs along aisles, items on shelf faces, reference tags at
// their surveyed points, people walking) and the anchors' reports of them (core::Measurement), with
// the ground truth beside every report. Seeded: the same site, options and seed give the same
// stream, however Step is called (each tag's motion and noise advance only at its own report
// times).
//
// Time: one clock, the measurement time (s, as in core::Measurement::t). Reports start at
// options.start_time. Not thread safe; the caller owns one Simulator per thread.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/measurement.h"
#include "core/site.h"
#include "core/types.h"
#include "sim/measurement_model.h"

namespace rtls::sim {

struct MotionOptions {
  double agv_min_speed = 0.5;            // m/s, cruise speed drawn per leg in [min, max]
  double agv_max_speed = 2.0;            // m/s
  double agv_accel = 0.5;                // m/s^2, both accelerating and braking
  double agv_turn_probability = 0.35;    // chance to turn into a crossing aisle at a junction
  double agv_stop_probability = 0.15;    // chance to stop at the end of a leg
  double agv_stop_min = 2.0;             // s
  double agv_stop_max = 8.0;             // s
  double person_min_speed = 0.7;         // m/s
  double person_max_speed = 1.5;         // m/s
  double person_pause_max = 5.0;         // s, pause at each waypoint drawn in [0, max]
  double item_move_rate = 1.0 / 1800.0;  // moves per s per item (mean dwell 30 min)
  double item_carry_speed = 1.2;         // m/s while an item is carried to its new shelf
  // >= 0: an item without a declared height put on a shelf that lists `levels` stands on one of
  // them (drawn at random) at this height (m) above the level, and is set down at the new shelf's
  // level when carried (z stays the old one during the carry). < 0: items keep their height.
  double item_level_offset = -1.0;
};

struct SimOptions {
  std::uint64_t seed = 1;
  double start_time = 0.0;          // s: measurement time of the simulation's start
  double duration = -1.0;           // s after start_time with reports; < 0: unlimited
  double rate_hz = 10.0;            // reports (epochs) per tag per second (> 0)
  double item_rate_hz = -1.0;       // items' rate; < 0: rate_hz
  double reference_rate_hz = -1.0;  // reference tags' rate; < 0: rate_hz
  // Tags to simulate; empty: every tag of the site. Ids not in the site are simulated as people.
  std::vector<std::string> tags;
  MotionOptions motion;
  MeasureOptions measure;  // report type and noise (sim/measurement_model.h)
};

// The true state of one tag at its latest report time.
struct TruthState {
  std::string tag;
  core::TagKind kind = core::TagKind::kUnknown;
  double t = 0.0;
  core::Vec3 pos = core::Vec3::Zero();
  core::Vec3 vel = core::Vec3::Zero();
  bool moving = false;
};

class Simulator {
 public:
  // The site is copied. Options outside their range are clamped (rate_hz <= 0 becomes 1).
  Simulator(const core::Site& site, SimOptions options);
  ~Simulator();
  Simulator(const Simulator&) = delete;
  Simulator& operator=(const Simulator&) = delete;
  Simulator(Simulator&&) noexcept;
  Simulator& operator=(Simulator&&) noexcept;

  // Advances to time t (s, measurement time), appending every report generated in (last, t] in
  // time order (ties in tag order). A t not after the last one appends nothing.
  void Step(double t, std::vector<SimReport>* out);

  // Every simulated tag's state at its latest report (before its first report: its start state).
  const std::vector<TruthState>& truth() const;
  double now() const;  // the last t given to Step (start_time before the first)
  const core::Site& site() const;
  const SimOptions& options() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Adds `count` tags of `kind` named prefix + zero-padded number ("sim-agv-00001"...) to the site,
// for load tests. Reference tags get a position in free space at the site's tag height.
void AddSyntheticTags(core::Site* site, core::TagKind kind, int count, const std::string& prefix,
                      std::uint64_t seed = 1);

}  // namespace rtls::sim
