// rtls-sim-accuracy: runs the built-in simulator of a site through the Engine (as `rtls-server
// --simulate` does, without the server) and prints what the live map's accuracy panel would show,
// against the simulator's truth: the share of links in line of sight, through racks with the direct
// path detected, or with the direct path lost; the share of fixes that reject anchors; per zone the
// Engine's predicted RMSE / CEP95 (Cramer-Rao bound over the zone), the bound of each epoch from
// the anchors it actually heard without a lost direct path, the reference tags' measured figures,
// and every fix against truth; and the Engine's time per report.
//   rtls-sim-accuracy [--site FILE] [--seconds S] [--seed N] [--rate HZ] [--item-rate HZ]
//                     [--reference-rate HZ] [--nlos racks|uniform|off] [--max-range M]
//                     [--max-links N]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <deque>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <unordered_map>
#include <vector>

#include "core/bounds.h"
#include "core/engine.h"
#include "core/site.h"
#include "core/site_geometry.h"
#include "core/stats.h"
#include "sim/simulator.h"

namespace {

using rtls::core::Vec3;

struct Truth {
  double t = 0.0;
  Vec3 pos = Vec3::Zero();
  double crb = -1.0;  // m, horizontal bound from the epoch's anchors without a lost direct path
};

struct ZoneAcc {
  std::vector<double> errors;      // every fix vs truth, by the truth's zone
  std::vector<double> ref_errors;  // reference tags only
  double crb_ss = 0.0;             // sum of squared epoch bounds
  int crb_n = 0;
  int fixes = 0;
  int rejecting = 0;
};

int Usage(const char* why) {
  std::cerr << "rtls-sim-accuracy: " << why
            << "\nusage: rtls-sim-accuracy [--site FILE] [--seconds S] [--seed N] [--rate HZ] "
               "[--item-rate HZ] [--reference-rate HZ] [--nlos racks|uniform|off] [--max-range M] "
               "[--max-links N]\n";
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  std::string site_path = std::string(RTLS_CONFIG_DIR) + "/demo-warehouse.json";
  double seconds = 60.0;
  std::string debug_tag;  // prints this tag's links, one line per epoch
  rtls::sim::SimOptions options;
  // The server's --simulate defaults (config/server.md, simulate.*).
  options.rate_hz = 10.0;
  options.item_rate_hz = 1.0;
  options.reference_rate_hz = 2.0;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (i + 1 >= argc) return Usage((arg + " needs a value").c_str());
    const std::string v = argv[++i];
    char* end = nullptr;
    const double x = std::strtod(v.c_str(), &end);
    const bool number = end != v.c_str() && *end == '\0' && std::isfinite(x);
    if (arg == "--debug-tag") {
      debug_tag = v;
    } else if (arg == "--site") {
      site_path = v;
    } else if (arg == "--nlos") {
      if (v == "off") {
        options.measure.nlos = false;
      } else if (v == "uniform") {
        options.measure.nlos_model = rtls::sim::NlosModel::kUniform;
      } else if (v != "racks") {
        return Usage("--nlos: expected racks, uniform or off");
      }
    } else if (!number || x <= 0.0) {
      return Usage((arg + ": expected a positive number").c_str());
    } else if (arg == "--seconds") {
      seconds = x;
    } else if (arg == "--seed") {
      options.seed = static_cast<std::uint64_t>(x);
    } else if (arg == "--rate") {
      options.rate_hz = x;
    } else if (arg == "--item-rate") {
      options.item_rate_hz = x;
    } else if (arg == "--reference-rate") {
      options.reference_rate_hz = x;
    } else if (arg == "--max-links") {
      options.measure.max_links = static_cast<int>(x);
    } else if (arg == "--max-range") {
      options.measure.max_range = x;
    } else {
      return Usage(("unknown option " + arg).c_str());
    }
  }
  std::ifstream in(site_path);
  if (!in) return Usage(("cannot read " + site_path).c_str());
  std::stringstream text;
  text << in.rdbuf();
  rtls::core::Site site;
  const rtls::core::Status st = rtls::core::ParseSite(text.str(), &site);
  if (!st.ok()) return Usage((site_path + ": " + st.message()).c_str());

  options.start_time = 1.7e9;
  options.duration = seconds;
  rtls::sim::Simulator sim(site, options);
  rtls::core::Engine engine(site);
  std::unordered_map<std::string, int> anchor_index;
  for (size_t i = 0; i < site.anchors.size(); ++i)
    anchor_index[site.anchors[i].id] = static_cast<int>(i);
  std::unordered_map<std::string, std::deque<Truth>> pending;
  std::map<std::string, ZoneAcc> zones;
  std::map<std::string, ZoneAcc> kinds;  // the same figures per tag kind
  for (const auto& z : site.zones) zones[z.id];
  double links = 0, ddp = 0, udp = 0, reports = 0, in_range_sum = 0, reported_sum = 0;
  int in_range_max = 0, reported_max = 0;
  double excess_sum[3] = {0, 0, 0}, excess_big[3] = {0, 0, 0}, excess_n[3] = {0, 0, 0};
  double fixes = 0, rejecting = 0, unmatched = 0;
  double engine_seconds = 0.0;
  double refused = 0.0;  // reports the engine refused (unknown anchor, bad epoch): printed below
  rtls::core::BoundOptions bound;
  bound.sigma = site.radio.range_sigma;

  std::vector<rtls::sim::SimReport> batch;
  rtls::core::EngineOutput out;
  const double dt = 0.05;
  for (double t = options.start_time + dt; t <= options.start_time + seconds + 1.0; t += dt) {
    batch.clear();
    sim.Step(t, &batch);
    for (rtls::sim::SimReport& r : batch) {
      ++reports;
      int in_range = 0;
      for (const auto& a : site.anchors)
        in_range += (a.pos - r.true_pos).norm() <= options.measure.max_range ? 1 : 0;
      in_range_sum += in_range;
      in_range_max = std::max(in_range_max, in_range);
      Truth truth{r.t, r.true_pos, -1.0};
      if (const auto* e = std::get_if<rtls::core::RangeEpoch>(&r.m)) {
        const int n = static_cast<int>(e->ranges.size());
        reported_sum += n;
        reported_max = std::max(reported_max, n);
        links += n;
        ddp += static_cast<double>(r.nlos_anchors.size() - r.blocked_anchors.size());
        udp += static_cast<double>(r.blocked_anchors.size());
        std::vector<Vec3> good;
        for (const auto& g : e->ranges) {
          const auto& anchor = site.anchors[static_cast<size_t>(anchor_index[g.anchor])];
          const double excess = g.d - anchor.bias - (anchor.pos - r.true_pos).norm();
          const bool is_nlos = std::find(r.nlos_anchors.begin(), r.nlos_anchors.end(), g.anchor) !=
                               r.nlos_anchors.end();
          const bool is_lost = std::find(r.blocked_anchors.begin(), r.blocked_anchors.end(),
                                         g.anchor) != r.blocked_anchors.end();
          const int cls = is_lost ? 2 : (is_nlos ? 1 : 0);
          excess_sum[cls] += excess;
          excess_big[cls] += excess > 3.0 * site.radio.range_sigma ? 1.0 : 0.0;
          excess_n[cls] += 1.0;
          if (r.tag == debug_tag) std::printf("%s:%d:%+.2f ", g.anchor.c_str(), cls, excess);
          if (std::find(r.blocked_anchors.begin(), r.blocked_anchors.end(), g.anchor) !=
              r.blocked_anchors.end())
            continue;
          good.push_back(site.anchors[static_cast<size_t>(anchor_index[g.anchor])].pos);
        }
        if (r.tag == debug_tag) std::printf("\n");
        const rtls::core::PointBound b = rtls::core::CramerRaoBound(
            good.data(), static_cast<int>(good.size()), r.true_pos, bound);
        if (b.ok) truth.crb = b.rmse;
        if (r.tag == debug_tag) std::printf("  crb %.3f\n", b.ok ? b.rmse : -1.0);
      }
      pending[r.tag].push_back(truth);
      out.fixes.clear();
      out.events.clear();
      const auto t0 = std::chrono::steady_clock::now();
      if (!engine.Push(r.m, r.t, &out).ok()) refused += 1.0;
      engine_seconds +=
          std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      for (const rtls::core::Fix& f : out.fixes) {
        auto& q = pending[f.tag];
        while (!q.empty() && q.front().t < f.t - 1e-9) q.pop_front();
        if (q.empty() || std::abs(q.front().t - f.t) > 1e-9) {
          ++unmatched;
          continue;
        }
        const Truth& tr = q.front();
        if (f.tag == debug_tag) {
          std::printf("  fix err %.3f rejected %zu\n", (f.pos.head<2>() - tr.pos.head<2>()).norm(),
                      f.rejected.size());
        }
        ++fixes;
        rejecting += f.rejected.empty() ? 0 : 1;
        const rtls::core::Zone* z = rtls::core::ZoneAt(site, tr.pos.head<2>());
        if (z == nullptr) continue;
        ZoneAcc& acc = zones[z->id];
        const double err = (f.pos.head<2>() - tr.pos.head<2>()).norm();
        acc.errors.push_back(err);
        ++acc.fixes;
        acc.rejecting += f.rejected.empty() ? 0 : 1;
        if (engine.KindOf(f.tag) == rtls::core::TagKind::kReference) acc.ref_errors.push_back(err);
        ZoneAcc& kind = kinds[rtls::core::TagKindName(engine.KindOf(f.tag))];
        kind.errors.push_back(err);
        ++kind.fixes;
        kind.rejecting += f.rejected.empty() ? 0 : 1;
        if (tr.crb > 0.0) {
          acc.crb_ss += tr.crb * tr.crb;
          ++acc.crb_n;
        }
      }
    }
    out.fixes.clear();
    engine.Tick(t, &out);
  }
  const double share = links > 0 ? 1.0 / links : 0.0;
  std::printf(
      "site %s: %zu anchors, %zu tags, %.0f s simulated, seed %llu, nlos %s, max range %.0f m\n",
      site.name.c_str(), site.anchors.size(), site.tags.size(), seconds,
      static_cast<unsigned long long>(options.seed),
      !options.measure.nlos                                          ? "off"
      : options.measure.nlos_model == rtls::sim::NlosModel::kUniform ? "uniform"
                                                                     : "racks",
      options.measure.max_range);
  std::printf(
      "anchors in range per epoch: mean %.1f, max %d; reported per epoch: mean %.1f, max %d\n",
      reports > 0 ? in_range_sum / reports : 0.0, in_range_max,
      reports > 0 ? reported_sum / reports : 0.0, reported_max);
  std::printf(
      "links: %.0f; line of sight %.1f %%, through a rack with the direct path %.1f %%, direct "
      "path lost %.1f %%\n",
      links, 100.0 * (links - ddp - udp) * share, 100.0 * ddp * share, 100.0 * udp * share);
  for (int c = 0; c < 3; ++c) {
    static const char* kName[3] = {"line of sight", "direct path through a rack",
                                   "direct path lost"};
    if (excess_n[c] > 0) {
      std::printf("  %s: mean excess %.3f m, %.1f %% beyond 3 sigma\n", kName[c],
                  excess_sum[c] / excess_n[c], 100.0 * excess_big[c] / excess_n[c]);
    }
  }
  std::printf("reports refused by the engine: %.0f\n", refused);
  std::printf(
      "fixes: %.0f (unmatched %.0f), rejecting anchors %.1f %%; engine %.1f us per report, %.1f ms "
      "per simulated s (wall clock)\n",
      fixes, unmatched, fixes > 0 ? 100.0 * rejecting / fixes : 0.0,
      reports > 0 ? 1e6 * engine_seconds / reports : 0.0, 1e3 * engine_seconds / seconds);
  std::printf(
      "\n| zone | predicted RMSE / CEP95 (engine) | epoch CRB RMS | reference tags RMSE / CEP95 "
      "(n) "
      "| all fixes RMSE / CEP95 / max (n) | rejecting |\n|---|---|---|---|---|---|\n");
  const double t_end = options.start_time + seconds;
  std::vector<double> all;
  for (const auto& z : site.zones) {
    const ZoneAcc& acc = zones[z.id];
    const rtls::core::ZoneStats zs = engine.Stats(z.id, t_end);
    const rtls::core::ErrorStats e = rtls::core::ComputeErrorStats(acc.errors);
    const rtls::core::ErrorStats r = rtls::core::ComputeErrorStats(acc.ref_errors);
    all.insert(all.end(), acc.errors.begin(), acc.errors.end());
    char ref[64] = "-";
    if (r.n > 0) std::snprintf(ref, sizeof ref, "%.3f / %.3f (%d)", r.rmse, r.cep95, r.n);
    std::printf("| %s %s | %.3f / %.3f | %.3f | %s | %.3f / %.3f / %.2f (%d) | %.1f %% |\n",
                z.id.c_str(), z.name.c_str(), zs.predicted_rmse, zs.predicted_cep95,
                acc.crb_n ? std::sqrt(acc.crb_ss / acc.crb_n) : 0.0, ref, e.rmse, e.cep95, e.max,
                e.n, acc.fixes ? 100.0 * acc.rejecting / acc.fixes : 0.0);
  }
  const rtls::core::ErrorStats a = rtls::core::ComputeErrorStats(all);
  std::printf("| all | | | | %.3f / %.3f / %.2f (%d) | %.1f %% |\n", a.rmse, a.cep95, a.max, a.n,
              fixes > 0 ? 100.0 * rejecting / fixes : 0.0);
  std::printf("\n| kind | RMSE / CEP95 / max (n) | rejecting |\n|---|---|---|\n");
  for (const auto& [kind, acc] : kinds) {
    const rtls::core::ErrorStats e = rtls::core::ComputeErrorStats(acc.errors);
    std::printf("| %s | %.3f / %.3f / %.2f (%d) | %.1f %% |\n", kind.c_str(), e.rmse, e.cep95,
                e.max, e.n, acc.fixes ? 100.0 * acc.rejecting / acc.fixes : 0.0);
  }
  return 0;
}
