// rtls-items: the items scenario of issue 14 (sim/item_scenario.h) on a site, printed: at-rest
// accuracy, shelf and level, moves flagged and placed, engine time per report. Seeded.
//   rtls-items [--site FILE] [--seconds S] [--seed N] [--rate HZ] [--items N] [--moved SHARE]
//              [--max-links N] [--levels STEP] [--solve-height] [--moves]
// --solve-height: no item declares its height; they stand on random levels and the dwell solves z.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>
#include <type_traits>

#include "core/site.h"
#include "sim/item_scenario.h"
#include "tools/cli_args.h"

namespace {

int Usage(const char* why) {
  std::cerr << "rtls-items: " << why
            << "\nusage: rtls-items [--site FILE] [--seconds S] [--seed N] [--rate HZ] [--items N] "
               "[--moved SHARE] [--max-links N] [--levels STEP] [--solve-height] [--moves]\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::string site_path = std::string(RTLS_CONFIG_DIR) + "/demo-warehouse.json";
  rtls::sim::ItemScenarioOptions o;
  double level_step = 1.2;
  bool list_moves = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto next = [&]() -> const char* { return i + 1 < argc ? argv[++i] : nullptr; };
    const char* v = nullptr;
    if (a == "--moves") {
      list_moves = true;
      continue;
    }
    if (a == "--solve-height") {
      o.declare_heights = false;
      continue;
    }
    if ((v = next()) == nullptr) return Usage(("missing value for " + a).c_str());
    std::string error;
    const auto number = [&](double lo, double hi, double* out) {
      const std::optional<double> x = rtls::tools::ParseNumberArg(a, v, lo, hi, &error);
      if (x) *out = *x;
      return x.has_value();
    };
    const auto whole = [&](long long lo, long long hi, auto* out) {
      const std::optional<long long> x = rtls::tools::ParseIntArg(a, v, lo, hi, &error);
      if (x) *out = static_cast<std::remove_pointer_t<decltype(out)>>(*x);
      return x.has_value();
    };
    bool ok = true;
    if (a == "--site") {
      site_path = v;
    } else if (a == "--seconds") {
      ok = number(0.001, 1e7, &o.duration);
    } else if (a == "--seed") {
      ok = whole(0, 1LL << 53, &o.seed);
    } else if (a == "--rate") {
      ok = number(0.001, 1e4, &o.rate_hz);
    } else if (a == "--items") {
      ok = whole(1, 1000000, &o.items);
    } else if (a == "--moved") {
      ok = number(0.0, 1.0, &o.moved_share);
    } else if (a == "--max-links") {
      ok = whole(0, 1024, &o.max_links);
    } else if (a == "--levels") {
      ok = number(0.01, 100.0, &level_step);
    } else {
      return Usage(("unknown option " + a).c_str());
    }
    if (!ok) return Usage(error.c_str());
  }
  std::ifstream in(site_path);
  if (!in) return Usage(("cannot read " + site_path).c_str());
  std::ostringstream text;
  text << in.rdbuf();
  rtls::core::Site site;
  if (const rtls::core::Status st = rtls::core::ParseSite(text.str(), &site); !st) {
    std::cerr << "rtls-items: " << site_path << ": " << st.message() << "\n";
    return 1;
  }
  rtls::sim::AddShelfLevels(&site, level_step);
  const auto t0 = std::chrono::steady_clock::now();
  const rtls::sim::ItemScenarioResult r = rtls::sim::RunItemScenario(site, o);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf(
      "site %s, %d items (%s), %.0f s at %.1f Hz, %d links, seed %llu: %d reports, %.1f %% of "
      "links through racks\n",
      site.name.c_str(), r.items, o.declare_heights ? "heights declared" : "heights solved",
      o.duration, o.rate_hz, o.max_links, static_cast<unsigned long long>(o.seed), r.reports,
      100.0 * r.nlos_share);
  std::printf("at rest (>= %.0f s): %d samples, RMSE %.4f m (z %.4f m), p95 %.4f m, max %.3f m\n",
              o.settled_after, r.rest_samples, r.rest_rmse, r.rest_rmse_z, r.rest_p95, r.rest_max);
  std::printf(
      "  baseline, each epoch's plain Gauss-Newton fix: %d samples, RMSE %.4f m, p95 %.4f m\n",
      r.baseline_samples, r.baseline_rmse, r.baseline_p95);
  std::printf("  right shelf %.2f %%, right level %.2f %% (%d samples on levels >= 0.4 m apart)\n",
              100.0 * r.shelf_right, 100.0 * r.level_right, r.level_samples);
  std::printf(
      "at the end: %d items at rest, RMSE %.4f m, right shelf %.2f %%, right level %.2f %%\n",
      r.end_items, r.end_rmse, 100.0 * r.end_shelf_right, 100.0 * r.end_level_right);
  int zone_changes = 0, zone_events = 0;
  for (const auto& m : r.moves) {
    if (m.stop >= 0.0 && m.from_zone != m.to_zone && !m.to_zone.empty()) {
      ++zone_changes;
      if (m.zone_event) ++zone_events;
    }
  }
  std::printf(
      "moves: %zu (%d unflagged, %d finished but not placed), flagged within %.2f s, placed "
      "within %.2f s of stopping; %d false flags; zone changes %d, with the enter event %d\n",
      r.moves.size(), r.moves_unflagged, r.moves_unplaced, r.max_flag_latency, r.max_place_latency,
      r.false_moves, zone_changes, zone_events);
  std::printf("item reports without an item object: %d\n", r.missing_item);
  std::printf("wall %.2f s, %.2f us per report (simulator + engine)\n", wall,
              1e6 * wall / std::max(1, r.reports));
  if (list_moves) {
    for (const auto& [tag, t] : r.false_flags)
      std::printf("  false flag %s at %.2f\n", tag.c_str(), t);
    for (size_t i = 0; i < r.worst_items.size() && i < 10; ++i) {
      std::printf("  worst at rest %s %.3f m\n", r.worst_items[i].first.c_str(),
                  r.worst_items[i].second);
    }
    for (const auto& m : r.moves) {
      std::printf("  %s start %.2f stop %.2f flagged %+.2f placed %+.2f %s->%s%s\n", m.tag.c_str(),
                  m.start, m.stop, m.flagged < 0 ? -1.0 : m.flagged - m.start,
                  m.placed < 0 ? -1.0 : m.placed - m.stop, m.from_zone.c_str(), m.to_zone.c_str(),
                  m.zone_event ? " (event)" : "");
    }
  }
  return 0;
}
