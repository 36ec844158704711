// The items scenario (issue 14): a site's items on its shelves' levels, a share of them moved at
// random times, simulated with the rack NLOS model and run through the core::Engine; the figures
// the acceptance asks for, measured against the simulator's truth. The test runs a short version
// (tests/sim/item_scenario_test.cc), rtls-items the long one (tools/items). Seeded.
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "core/engine.h"
#include "core/site.h"

namespace rtls::sim {

struct ItemScenarioOptions {
  std::uint64_t seed = 1;
  double duration = 120.0;    // s of reports
  double rate_hz = 2.0;       // each item's report rate
  double moved_share = 0.2;   // expected share of items moved once in the run (Poisson rate)
  double level_offset = 0.3;  // m: an item's tag stands this high above its level
  int items = -1;             // the site's first N items (< 0: all of them)
  int max_links = 6;          // anchors an item ranges with per epoch (MeasureOptions::max_links)
  // true: each item's height is declared in the site (level k = a hash of its id, mod 4, at
  // 1.2 k + level_offset m), solved at, and kept when it is moved (to the same level elsewhere).
  // false: no height declared; items stand on a random level of their shelf and the dwell solves z.
  bool declare_heights = true;
  double settled_after =
      5.0;  // s at rest (truth) before an estimate counts for the at-rest figures
  double placed_within = 0.10;  // m: a moved item is placed again once its estimate is this close
  core::EngineOptions engine;
};

// One truth move of one item: when it started and stopped (conservative: the last report at rest
// before, the last report moving), when the estimator flagged it and placed it again (-1: never).
struct ItemMove {
  std::string tag;
  double start = 0.0;
  double stop = -1.0;
  double flagged = -1.0;
  double placed = -1.0;
  std::string from_zone, to_zone;
  bool zone_event = false;  // an enter event of to_zone after the start (when the zone changed)
};

struct ItemScenarioResult {
  int items = 0;
  int reports = 0;
  // At rest (>= settled_after s since the item was set down): samples at each report.
  int rest_samples = 0;
  double rest_rmse = 0.0;    // m, horizontal
  double rest_rmse_z = 0.0;  // m, height (solved z against the true z)
  double rest_p95 = 0.0;     // m, horizontal
  double rest_max = 0.0;     // m, horizontal
  // The baseline at the same samples: each epoch's own plain Gauss-Newton fix (SolveToa2D at the
  // true height, no outlier rejection), m horizontal; epochs it could not solve are not counted.
  double baseline_rmse = 0.0;
  double baseline_p95 = 0.0;
  int baseline_samples = 0;
  double shelf_right = 0.0;  // share of samples with the truth's shelf
  double level_right = 0.0;  // share of samples (on shelves with levels >= 0.4 m apart)
  int level_samples = 0;
  // The same three at the run's end, per item at rest.
  double end_rmse = 0.0;
  double end_shelf_right = 0.0;
  double end_level_right = 0.0;
  int end_items = 0;
  // Moves.
  std::vector<ItemMove> moves;
  double max_flag_latency = 0.0;   // s, over the moves flagged
  double max_place_latency = 0.0;  // s, over the moves finished and placed
  int moves_unflagged = 0;
  int moves_unplaced = 0;  // finished moves never placed again
  int false_moves = 0;     // flags while the truth was at rest the whole time
  std::vector<std::pair<std::string, double>> false_flags;  // (tag, t) of each
  // Per item, its largest at-rest error (m), largest first (diagnostics).
  std::vector<std::pair<std::string, double>> worst_items;
  int missing_item = 0;     // item reports after which Engine::Item had no estimate
  double nlos_share = 0.0;  // share of reported links whose straight path crosses a rack
};

// Adds levels to the shelves that list none: every `step` m from 0 below the shelf's height.
void AddShelfLevels(core::Site* site, double step = 1.2);

// Runs the scenario on `site` (its items, as listed; shelves should list levels for the level
// figures: AddShelfLevels).
ItemScenarioResult RunItemScenario(const core::Site& site, const ItemScenarioOptions& options);

}  // namespace rtls::sim
