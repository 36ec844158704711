#include "tools/eval/experiments.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>
#include <sstream>

#include "core/batch/static_batch.h"
#include "core/bounds.h"
#include "core/engine.h"
#include "core/kmeans.h"
#include "core/measurement.h"
#include "core/ranging.h"
#include "core/site_geometry.h"
#include "core/stats.h"
#include "core/tdoa_solver.h"
#include "core/toa_solver.h"
#include "sim/measurement_model.h"

namespace rtls::eval {
namespace {

using core::Vec2;
using core::Vec3;

std::string Mm(double metres) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f", metres * 1000.0);
  return buf;
}
std::string Pct(double share) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f %%", share * 100.0);
  return buf;
}
std::string Num(double v, const char* fmt = "%.2f") {
  char buf[32];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

double Mean(const std::vector<double>& v) {
  double s = 0.0;
  for (double x : v) s += x;
  return v.empty() ? 0.0 : s / static_cast<double>(v.size());
}
double StdDev(const std::vector<double>& v) {
  const double m = Mean(v);
  double s = 0.0;
  for (double x : v) s += (x - m) * (x - m);
  return v.size() < 2 ? 0.0 : std::sqrt(s / static_cast<double>(v.size() - 1));
}
double Share(const std::vector<double>& v, double lo, double hi) {
  if (v.empty()) return 0.0;
  size_t n = 0;
  for (double x : v) n += (x >= lo && x < hi) ? 1 : 0;
  return static_cast<double>(n) / static_cast<double>(v.size());
}

// --- The first paper's ranging, as raw exchanges ---------------------------------------------
//
// Chosen to match its table 1 (DW1000, 60 x 46 m warehouse): each leg's time of flight carries a
// positive channel bias b(d) = 15 mm + 0.6 mm/m * d (its SDS "difference" column, 21-48 mm) and
// Gaussian noise of 70 mm on the round trip (so one-sided TWR scatters 35 mm, SDS 25 mm: its RMSE
// columns, 18-40 and 28-60 mm). The crystals differ by 0.73 ppm and the reply delays are 0.5 ms,
// so single-sided TWR reads 0.5 * c * Db * de = 55 mm long (its TWR difference column minus SDS).
struct PaperOneRadio {
  double bias0 = 0.015;  // m
  double bias_per_m = 0.0006;
  double leg_sigma = 0.07;  // m of round-trip distance
  double e_initiator = 0.5e-6;
  double e_responder = -0.23e-6;
  double reply = 0.5e-3;  // s
  double reply_jitter = 20e-6;
};

// One exchange between a tag and an anchor `d` metres apart, in DW1000 ticks.
core::TwrExchange MakeExchange(double d, const PaperOneRadio& r, std::mt19937_64& rng) {
  std::normal_distribution<double> leg(0.0, r.leg_sigma / core::kSpeedOfLight);
  std::uniform_real_distribution<double> jitter(-r.reply_jitter, r.reply_jitter);
  const double tof = (d + r.bias0 + r.bias_per_m * d) / core::kSpeedOfLight;
  const double db = r.reply + jitter(rng);
  const double da = r.reply + jitter(rng);
  const double ea = r.e_initiator, eb = r.e_responder;
  auto ticks = [](double s) { return std::round(s / core::kDwTickSeconds); };
  core::TwrExchange x;
  x.unit = core::TimeUnit::kDwTicks;
  x.ra = ticks((1.0 + ea) * (2.0 * tof + db + leg(rng)));
  x.db = ticks((1.0 + eb) * db);
  x.rb = ticks((1.0 + eb) * (2.0 * tof + da + leg(rng)));
  x.da = ticks((1.0 + ea) * da);
  return x;
}

double MeasureDistance(double d, core::TwrFormula formula, const PaperOneRadio& r,
                       std::mt19937_64& rng) {
  const core::TwrRange range = core::ComputeTwrRange(MakeExchange(d, r, rng), formula);
  return range.distance;
}

// The paper's five static points (mm in its table 2) and its figures: SDS deviation / RMSE, TWR
// deviation / RMSE (mm).
struct PaperPoint {
  double x, y;
  double sds_dev, sds_rmse, twr_dev, twr_rmse;
};
constexpr PaperPoint kPaperOnePoints[] = {
    {5.800, 9.950, 9.15, 18.15, 55.95, 49.37},    {22.250, 9.950, 11.40, 16.06, 65.43, 56.41},
    {22.250, 5.100, 47.07, 24.91, 94.07, 95.85},  {14.026, 11.000, 24.66, 34.35, 79.70, 85.72},
    {14.026, 5.700, 27.87, 63.80, 73.54, 115.82},
};
// Its table 3: mean deviation from the walked path and RMSE (mm), paths 1-9.
constexpr double kPaperOneDynamic[9][2] = {{68.23, 30.65}, {65.06, 28.81}, {82.66, 41.11},
                                           {69.02, 51.26}, {77.69, 83.50}, {58.25, 58.80},
                                           {78.30, 71.39}, {57.23, 21.11}, {64.14, 39.28}};

std::vector<core::RangeObservation> PaperOneEpoch(const core::Site& site, const Vec3& p,
                                                  core::TwrFormula formula, const PaperOneRadio& r,
                                                  std::mt19937_64& rng) {
  std::vector<core::RangeObservation> obs;
  for (const core::Anchor& a : site.anchors) {
    core::RangeObservation o;
    o.anchor = a.pos;
    o.range = MeasureDistance((p - a.pos).norm(), formula, r, rng);
    o.sigma = site.radio.range_sigma;
    obs.push_back(o);
  }
  return obs;
}

core::RangeEpoch ToEpoch(const core::Site& site, const std::string& tag, double t,
                         const std::vector<core::RangeObservation>& obs) {
  core::RangeEpoch e;
  e.tag = tag;
  e.t = t;
  for (size_t i = 0; i < obs.size(); ++i) {
    e.ranges.push_back({site.anchors[i].id, obs[i].range, std::nullopt, std::nullopt});
  }
  return e;
}

// Runs the Engine over a stream of measurements and returns every fix it produced.
std::vector<core::Fix> RunEngine(core::Engine* engine, const std::vector<core::Measurement>& stream,
                                 const std::vector<double>& times) {
  std::vector<core::Fix> fixes;
  core::EngineOutput out;
  for (size_t i = 0; i < stream.size(); ++i) {
    out.fixes.clear();
    out.events.clear();
    (void)engine->Push(stream[i], times[i], &out);
    engine->Tick(times[i], &out);
    for (core::Fix& f : out.fixes) fixes.push_back(std::move(f));
  }
  return fixes;
}

core::Site WithTag(core::Site site, const std::string& id, core::TagKind kind, double height) {
  core::TagInfo tag;
  tag.id = id;
  tag.kind = kind;
  tag.height = height;
  site.tags.push_back(tag);
  return site;
}

}  // namespace

std::string Table::ToMarkdown() const {
  std::ostringstream os;
  os << "### " << title << "\n\n|";
  for (const std::string& h : header) os << ' ' << h << " |";
  os << "\n|";
  for (size_t i = 0; i < header.size(); ++i) os << " --- |";
  os << '\n';
  for (const auto& row : rows) {
    os << '|';
    for (const std::string& c : row) os << ' ' << c << " |";
    os << '\n';
  }
  if (!note.empty()) os << '\n' << note << '\n';
  return os.str();
}

std::string Table::ToCsv() const {
  auto quote = [](const std::string& s) {
    if (s.find_first_of(",\"") == std::string::npos) return s;
    std::string q = "\"";
    for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c);
    return q + "\"";
  };
  std::ostringstream os;
  for (size_t i = 0; i < header.size(); ++i) os << (i ? "," : "") << quote(header[i]);
  os << '\n';
  for (const auto& row : rows) {
    for (size_t i = 0; i < row.size(); ++i) os << (i ? "," : "") << quote(row[i]);
    os << '\n';
  }
  return os.str();
}

RangingResult RunRanging(const EvalOptions& options) {
  // Paper 1, table 1 (mm): SDS difference, RMSE; TWR difference, RMSE.
  constexpr double kPaper[6][5] = {
      {10, 20.98, 19.69, 71.61, 28.49},  {15, 28.10, 17.53, 80.67, 33.86},
      {20, 26.87, 37.05, 95.69, 44.05},  {30, 27.44, 20.63, 85.56, 46.04},
      {40, 49.39, 40.34, 110.38, 60.34}, {50, 47.77, 22.34, 110.77, 59.85}};
  const PaperOneRadio radio;
  const int n = options.quick ? 500 : 3000;
  std::mt19937_64 rng(options.seed);
  RangingResult result;
  result.table.id = "paper1_table1_ranging";
  result.table.title = "Paper 1, table 1: ranging error (mm) at 10-50 m";
  result.table.header = {
      "distance m",        "paper SDS diff", "paper SDS RMSE", "ours SDS diff",    "ours SDS RMSE",
      "ours SDS <=100 mm", "paper TWR diff", "paper TWR RMSE", "ours TWR diff",    "ours TWR RMSE",
      "ours TWR <=100 mm", "ours ADS diff",  "ours ADS RMSE",  "ours ADS <=100 mm"};
  for (const auto& p : kPaper) {
    const double d = p[0];
    std::vector<double> err[3];  // ss, sds, ads
    const core::TwrFormula formulas[3] = {core::TwrFormula::kSingleSided,
                                          core::TwrFormula::kSymmetric,
                                          core::TwrFormula::kAsymmetric};
    for (int k = 0; k < n; ++k) {
      // One exchange read with all three formulas: the same noise, the formulas' own errors.
      const core::TwrExchange x = MakeExchange(d, radio, rng);
      for (int f = 0; f < 3; ++f)
        err[f].push_back(core::ComputeTwrRange(x, formulas[f]).distance - d);
    }
    auto within = [](const std::vector<double>& e) {
      size_t c = 0;
      for (double v : e) c += std::abs(v) <= 0.1 ? 1 : 0;
      return static_cast<double>(c) / static_cast<double>(e.size());
    };
    result.distance.push_back(d);
    result.ss_within_100mm.push_back(within(err[0]));
    result.sds_within_100mm.push_back(within(err[1]));
    result.ads_within_100mm.push_back(within(err[2]));
    result.table.rows.push_back({Num(d, "%.0f"), Num(p[1], "%.1f"), Num(p[2], "%.1f"),
                                 Mm(Mean(err[1])), Mm(StdDev(err[1])), Pct(within(err[1])),
                                 Num(p[3], "%.1f"), Num(p[4], "%.1f"), Mm(Mean(err[0])),
                                 Mm(StdDev(err[0])), Pct(within(err[0])), Mm(Mean(err[2])),
                                 Mm(StdDev(err[2])), Pct(within(err[2]))});
  }
  result.table.note =
      "Simulated raw DW1000 exchanges (ticks), " + std::to_string(n) + " per distance, seed " +
      std::to_string(options.seed) +
      ". \"diff\" is mean(measured) - true and \"RMSE\" the scatter about that mean, as the paper "
      "uses them. Noise chosen to match the paper's raw figures: channel bias 15 mm + 0.6 mm/m, "
      "70 mm round-trip noise, crystals 0.73 ppm apart, 0.5 ms reply delays. The paper reports "
      ">= 95.4 % of SDS-TWR samples within 100 mm at every distance and < 70 % for TWR.";
  return result;
}

StaticResult RunStatic(const core::Site& agri, const EvalOptions& options) {
  const PaperOneRadio radio;
  const int n = options.quick ? 300 : 3000;
  const double height = agri.tag_height;
  std::mt19937_64 rng(options.seed + 1);
  core::SolverOptions gn;
  StaticResult result;
  result.table.id = "paper1_table2_static";
  result.table.title = "Paper 1, table 2: static positioning, deviation / RMSE (mm)";
  result.table.header = {"point m",
                         "paper SDS",
                         "ours SDS linear",
                         "ours SDS Gauss-Newton",
                         "ours SDS batch dev",
                         "paper TWR",
                         "ours TWR Gauss-Newton",
                         "ours TWR batch dev"};
  for (const PaperPoint& pt : kPaperOnePoints) {
    const Vec3 truth(pt.x, pt.y, height);
    std::vector<std::string> row = {Num(pt.x, "%.3f") + ", " + Num(pt.y, "%.3f"),
                                    Num(pt.sds_dev, "%.1f") + " / " + Num(pt.sds_rmse, "%.1f")};
    std::string twr_cells[2];
    for (int f = 0; f < 2; ++f) {
      const core::TwrFormula formula =
          f == 0 ? core::TwrFormula::kSymmetric : core::TwrFormula::kSingleSided;
      std::vector<std::vector<core::RangeObservation>> epochs;
      std::vector<Vec2> fixes_linear, fixes_gn;
      for (int k = 0; k < n; ++k) {
        epochs.push_back(PaperOneEpoch(agri, truth, formula, radio, rng));
        const auto& obs = epochs.back();
        const int m = static_cast<int>(obs.size());
        // The paper's closed-form linear solve (eq. 10/11), no iteration.
        const core::Solution a = core::SolveToaLinear2D(obs.data(), m, height);
        const core::Solution b = core::SolveToa2D(obs.data(), m, height, gn);
        if (a.ok()) fixes_linear.push_back(a.pos.head<2>());
        if (b.ok()) fixes_gn.push_back(b.pos.head<2>());
      }
      auto dev_rmse = [&](const std::vector<Vec2>& fixes) {
        Vec2 mean = Vec2::Zero();
        for (const Vec2& p : fixes) mean += p;
        mean /= std::max<double>(1.0, static_cast<double>(fixes.size()));
        double ss = 0.0;
        for (const Vec2& p : fixes) ss += (p - mean).squaredNorm();
        const double rmse =
            std::sqrt(ss / std::max<double>(1.0, static_cast<double>(fixes.size())));
        return Mm((mean - truth.head<2>()).norm()) + " / " + Mm(rmse);
      };
      // The batch starts where the dwell's fixes are, as the item estimator's does.
      Vec3 start(0.0, 0.0, height);
      for (const Vec2& p : fixes_gn) start.head<2>() += p / static_cast<double>(fixes_gn.size());
      const core::StaticEstimate batch =
          core::EstimateStaticPosition(epochs, height, core::StaticOptions(), &start);
      const double batch_dev = batch.ok() ? (batch.pos - truth).head<2>().norm() : -1.0;
      if (f == 0) {
        row.push_back(dev_rmse(fixes_linear));
        row.push_back(dev_rmse(fixes_gn));
        row.push_back(batch_dev >= 0 ? Mm(batch_dev) : "no convergence");
        result.paper_sds_deviation.push_back(pt.sds_dev / 1000.0);
        result.ours_batch_deviation.push_back(batch_dev);
      } else {
        twr_cells[0] = dev_rmse(fixes_gn);
        twr_cells[1] = batch_dev >= 0 ? Mm(batch_dev) : "no convergence";
      }
    }
    row.push_back(Num(pt.twr_dev, "%.1f") + " / " + Num(pt.twr_rmse, "%.1f"));
    row.push_back(twr_cells[0]);
    row.push_back(twr_cells[1]);
    result.table.rows.push_back(row);
  }
  result.table.note =
      "The paper's three anchors (0, 0), (50, 0), (25, 43.3) m, tag at " + Num(height, "%.1f") +
      " m, " + std::to_string(n) + " epochs per point, seed " + std::to_string(options.seed) +
      ", ranges from the table-1 radio model. Deviation = |mean fix - truth|, RMSE = scatter of "
      "the "
      "fixes about their mean (the paper's definitions). \"linear\" is the paper's closed form "
      "(eq. 10/11), \"Gauss-Newton\" our per-epoch solver, \"batch\" our robust estimate of the "
      "whole dwell. The channel's common positive bias is not calibrated here, so it remains in "
      "every column.";
  return result;
}

DynamicResult RunDynamic(const core::Site& agri_in, const EvalOptions& options) {
  const PaperOneRadio radio;
  const double height = agri_in.tag_height;
  const std::string tag = "eval-walker";
  const core::Site agri = WithTag(agri_in, tag, core::TagKind::kAgv, height);
  const double rate = 10.0, speed = 1.0;
  DynamicResult result;
  result.table.id = "paper1_table3_dynamic";
  result.table.title =
      "Paper 1, table 3: walking the aisle paths, mean deviation from the path / RMS (mm)";
  result.table.header = {"path",           "aisle",        "paper",
                         "ours raw fixes", "ours tracker", "ours tracker + lane"};
  const size_t paths = std::min<size_t>(9, agri.aisles.size());
  for (size_t i = 0; i < paths; ++i) {
    const core::Aisle& aisle = agri.aisles[i];
    std::mt19937_64 rng(options.seed * 1000 + i);
    auto points = sim::SamplePath(sim::AislePath(aisle, height), speed, rate, 1000.0);
    if (options.quick && points.size() > 300) points.resize(300);
    std::vector<core::Measurement> stream;
    std::vector<double> times;
    for (const sim::TrajectoryPoint& p : points) {
      stream.emplace_back(ToEpoch(
          agri, tag, p.t, PaperOneEpoch(agri, p.pos, core::TwrFormula::kSymmetric, radio, rng)));
      times.push_back(p.t);
    }
    double means[3], rms[3];
    for (int mode = 0; mode < 3; ++mode) {
      core::EngineOptions eo;
      eo.tracking = mode > 0;
      eo.lane_constraint = mode == 2;
      // The walker follows the aisle's centre line as a line-guided AGV does: a tight lane.
      eo.lane.lateral_sigma = 0.02;
      core::Engine engine(agri, eo);
      const std::vector<core::Fix> fixes = RunEngine(&engine, stream, times);
      // Deviation from the walked line: the lateral offset from the aisle's centre line.
      std::vector<double> dev;
      for (const core::Fix& f : fixes) {
        dev.push_back(std::abs(core::ProjectOntoAisle(aisle, f.pos.head<2>()).lateral));
      }
      const core::ErrorStats st = core::ComputeErrorStats(dev);
      means[mode] = st.mean;
      rms[mode] = st.rmse;
    }
    result.paper_mean.push_back(kPaperOneDynamic[i][0] / 1000.0);
    result.raw_mean.push_back(means[0]);
    result.tracker_mean.push_back(means[1]);
    result.lane_mean.push_back(means[2]);
    result.table.rows.push_back(
        {std::to_string(i + 1), aisle.id,
         Num(kPaperOneDynamic[i][0], "%.1f") + " / " + Num(kPaperOneDynamic[i][1], "%.1f"),
         Mm(means[0]) + " / " + Mm(rms[0]), Mm(means[1]) + " / " + Mm(rms[1]),
         Mm(means[2]) + " / " + Mm(rms[2])});
  }
  result.table.note =
      "The first " + std::to_string(paths) + " aisles of the site walked end to end at " +
      Num(speed, "%.1f") + " m/s, " + Num(rate, "%.0f") +
      " Hz SDS-TWR epochs from the paper's three "
      "anchors (table-1 radio model), seed " +
      std::to_string(options.seed) + (options.quick ? ", first 30 s of each path" : "") +
      ". Deviation = distance of each fix from the walked line (the paper's definition). Raw = the "
      "Engine's per-epoch solve; tracker = its constant-velocity Kalman filter; lane = the same "
      "with "
      "the soft aisle-centre constraint AGVs get.";
  return result;
}

ItemsResult RunItems(const core::Site& agri, const EvalOptions& options) {
  const int dwells = options.quick ? 40 : 200;
  const int epochs_per_dwell = 100;
  const double sigma = agri.radio.range_sigma;
  const double height = agri.tag_height;
  std::mt19937_64 rng(options.seed + 7);
  std::normal_distribution<double> noise(0.0, sigma);
  std::uniform_real_distribution<double> ux(agri.bounds_min.x(), agri.bounds_max.x());
  std::uniform_real_distribution<double> uy(agri.bounds_min.y(), agri.bounds_max.y());
  double ss_err = 0.0, ss_crb = 0.0;
  int n = 0;
  for (int k = 0; k < dwells; ++k) {
    Vec3 truth(ux(rng), uy(rng), height);
    std::vector<std::vector<core::RangeObservation>> epochs;
    for (int e = 0; e < epochs_per_dwell; ++e) {
      std::vector<core::RangeObservation> obs;
      for (const core::Anchor& a : agri.anchors) {
        core::RangeObservation o;
        o.anchor = a.pos;
        o.range = (truth - a.pos).norm() + noise(rng);
        o.sigma = sigma;
        obs.push_back(o);
      }
      epochs.push_back(std::move(obs));
    }
    const core::StaticEstimate est =
        core::EstimateStaticPosition(epochs, height, core::StaticOptions());
    const auto crb = core::StaticCrb(epochs, truth, true);
    if (!est.ok() || !crb) continue;
    ss_err += (est.pos - truth).head<2>().squaredNorm();
    ss_crb += (*crb)(0, 0) + (*crb)(1, 1);
    ++n;
  }
  ItemsResult result;
  result.rmse = n ? std::sqrt(ss_err / n) : 0.0;
  result.crb = n ? std::sqrt(ss_crb / n) : 0.0;
  result.table.id = "static_items_crb";
  result.table.title = "Static items: batch estimate vs its Cramer-Rao bound";
  result.table.header = {"dwells",  "epochs each",  "range sigma mm",
                         "RMSE mm", "batch CRB mm", "ratio"};
  result.table.rows.push_back({std::to_string(n), std::to_string(epochs_per_dwell), Mm(sigma),
                               Mm(result.rmse), Mm(result.crb),
                               Num(result.crb > 0 ? result.rmse / result.crb : 0.0)});
  result.table.note =
      "Items at uniform random places of the site's bounds, the site's anchors, "
      "Gaussian ranges, robust (Cauchy) batch estimate of each dwell, seed " +
      std::to_string(options.seed) + ". Target: RMSE within 1.2x the bound.";
  return result;
}

namespace {

// The second paper's glasshouse: its eight static points and K-means errors (table 1, m).
constexpr double kPaperTwoPoints[8][3] = {
    {5.36, 3.10, 0.088}, {10.05, 2.59, 0.070}, {13.76, 6.82, 0.022}, {7.93, 6.49, 0.052},
    {6.61, 1.42, 0.044}, {8.67, 4.54, 0.100},  {14.24, 6.98, 0.096}, {7.23, 7.96, 0.035}};

// The TDOA radio of the second paper (Ubisense): chosen so that raw fixes scatter as its section 3
// reports (errors above 120 mm, up to 260 mm; 8.3 % within 8 cm while driving).
sim::MeasureOptions PaperTwoRadio(double tdoa_sigma) {
  sim::MeasureOptions m;
  m.type = sim::ReportType::kTdoaArrivals;
  m.tdoa_sigma = tdoa_sigma;
  // The crop rows are foliage, not racks: the paper's raw scatter is matched by the noise alone.
  m.nlos = false;
  m.dropout = 0.0;
  m.max_range = 100.0;
  return m;
}
constexpr double kPaperTwoSigma = 0.20;  // m, one range difference

std::vector<core::ArrivalObservation> Arrivals(const core::Site& site, const core::TdoaBlink& b,
                                               double sigma) {
  std::vector<core::ArrivalObservation> obs;
  for (const core::TdoaArrival& a : b.arrivals) {
    const int i = site.AnchorIndex(a.anchor);
    if (i < 0) continue;
    obs.push_back({site.anchors[static_cast<size_t>(i)].pos, a.toa, sigma});
  }
  return obs;
}

}  // namespace

GreenhouseStaticResult RunGreenhouseStatic(const core::Site& gh, const EvalOptions& options) {
  const int blinks = options.quick ? 150 : 500;
  const double height = gh.tag_height;
  const core::LosIndex los(gh);
  std::vector<Vec2> all_fixes;
  std::vector<std::vector<Vec2>> fixes(8);
  std::vector<Vec2> batch(8, Vec2::Zero());
  std::vector<bool> batch_ok(8, false);
  core::SolverOptions solver;
  const Vec2 mid = 0.5 * (gh.bounds_min + gh.bounds_max);
  const Vec3 centre(mid.x(), mid.y(), height);
  for (int i = 0; i < 8; ++i) {
    const Vec3 truth(kPaperTwoPoints[i][0], kPaperTwoPoints[i][1], height);
    sim::MeasurementModel model(&gh, &los, PaperTwoRadio(kPaperTwoSigma), options.seed * 100 + i);
    std::vector<sim::SimReport> reports;
    for (int k = 0; k < blinks; ++k) {
      model.Measure("eval-point", truth, Vec3::Zero(), 100.0 + k * 0.1,
                    static_cast<std::uint32_t>(k), &reports);
    }
    // Our batch: per anchor, the median over the dwell of its arrival minus the reference's (robust
    // to the NLOS delays of single blinks), then one solve of those differences.
    std::vector<std::vector<double>> dd(gh.anchors.size());
    for (const sim::SimReport& r : reports) {
      const auto& blink = std::get<core::TdoaBlink>(r.m);
      const auto obs = Arrivals(gh, blink, model.tdoa_sigma() / std::sqrt(2.0));
      const int n = static_cast<int>(obs.size());
      // Three anchors give two differences for two unknowns: two roots. The start in the middle of
      // the house picks the one inside it, as any deployment would.
      const core::Solution s = core::SolveTdoaArrivals2D(obs.data(), n, height, solver, &centre);
      if (s.ok()) {
        fixes[static_cast<size_t>(i)].push_back(s.pos.head<2>());
        all_fixes.push_back(s.pos.head<2>());
      }
      if (blink.arrivals.size() == gh.anchors.size()) {
        for (size_t a = 1; a < blink.arrivals.size(); ++a) {
          dd[a].push_back((blink.arrivals[a].toa - blink.arrivals[0].toa) * core::kSpeedOfLight);
        }
      }
    }
    std::vector<core::PairObservation> pairs;
    for (size_t a = 1; a < gh.anchors.size(); ++a) {
      if (dd[a].empty()) continue;
      std::nth_element(dd[a].begin(), dd[a].begin() + static_cast<long>(dd[a].size() / 2),
                       dd[a].end());
      core::PairObservation p;
      p.a = gh.anchors[0].pos;
      p.b = gh.anchors[a].pos;
      p.dd = dd[a][dd[a].size() / 2];
      p.sigma = model.tdoa_sigma() / std::sqrt(static_cast<double>(dd[a].size()));
      pairs.push_back(p);
    }
    const core::Solution s =
        core::SolveTdoaPairs2D(pairs.data(), static_cast<int>(pairs.size()), height, solver);
    batch_ok[static_cast<size_t>(i)] = s.ok();
    batch[static_cast<size_t>(i)] = s.pos.head<2>();
  }
  // K-means over every point's fixes with k = 8, as the paper clusters its k static targets; each
  // true point takes its nearest centre.
  core::KMeansOptions kmo;
  kmo.seed = options.seed;
  const core::KMeansResult km = core::KMeans(all_fixes, 8, kmo);
  GreenhouseStaticResult result;
  result.table.id = "paper2_table1_static";
  result.table.title = "Paper 2, table 1: static TDOA points, error of the estimate (mm)";
  result.table.header = {"point m",      "paper K-means",      "ours raw fix RMSE",
                         "ours K-means", "ours mean of fixes", "ours robust batch"};
  std::vector<double> e_km, e_batch;
  for (int i = 0; i < 8; ++i) {
    const Vec2 truth(kPaperTwoPoints[i][0], kPaperTwoPoints[i][1]);
    double best = core::kInfiniteDistance;
    for (const Vec2& c : km.centres) best = std::min(best, (c - truth).norm());
    Vec2 mean = Vec2::Zero();
    double ss = 0.0;
    for (const Vec2& f : fixes[static_cast<size_t>(i)]) {
      mean += f;
      ss += (f - truth).squaredNorm();
    }
    const double nf =
        std::max<double>(1.0, static_cast<double>(fixes[static_cast<size_t>(i)].size()));
    mean /= nf;
    const double eb =
        batch_ok[static_cast<size_t>(i)] ? (batch[static_cast<size_t>(i)] - truth).norm() : -1.0;
    e_km.push_back(best);
    e_batch.push_back(eb);
    result.table.rows.push_back({Num(truth.x()) + ", " + Num(truth.y()), Mm(kPaperTwoPoints[i][2]),
                                 Mm(std::sqrt(ss / nf)), Mm(best), Mm((mean - truth).norm()),
                                 Mm(eb)});
  }
  result.kmeans_mean_error = Mean(e_km);
  result.batch_mean_error = Mean(e_batch);
  result.table.rows.push_back(
      {"mean", "63.4", "", Mm(result.kmeans_mean_error), "", Mm(result.batch_mean_error)});
  result.table.note =
      "The paper's glasshouse (anchors (0.1, 0.1), (25, 0), (12, 10) at 2.4 m), " +
      std::to_string(blinks) + " blinks per point, seed " + std::to_string(options.seed) +
      ". TDOA noise " + Mm(kPaperTwoSigma) +
      " mm per range difference, chosen to match the paper's "
      "raw scatter (errors above 120 mm, up to 260 mm). Raw fixes start from the house's centre "
      "(three anchors leave two roots). Robust batch = "
      "per-anchor median of the dwell's range differences, solved once.";
  return result;
}

GreenhouseDynamicResult RunGreenhouseDynamic(const core::Site& gh_in, const EvalOptions& options) {
  const std::string tag = "eval-robot";
  const double height = gh_in.tag_height;
  const core::Site gh = WithTag(gh_in, tag, core::TagKind::kAgv, height);
  const core::LosIndex los(gh);
  const double rate = 10.0;
  const double speeds[3] = {0.1, 0.2, 0.3};
  const size_t rows = std::min<size_t>(options.quick ? 1 : 4, gh.aisles.size());
  GreenhouseDynamicResult result;
  result.table.id = "paper2_tables2-4_dynamic";
  result.table.title = "Paper 2, tables 2-4: the robot along the rows, share of fixes by error";
  result.table.header = {"speed m/s", "method", "0-8 cm", "8-15 cm", "> 15 cm", "RMSE mm"};
  constexpr double kPaperRaw8 = 0.083, kPaperProjection8 = 0.313;
  for (double speed : speeds) {
    std::vector<double> err_raw, err_proj, err_trk;
    for (size_t row = 0; row < rows; ++row) {
      sim::MeasurementModel model(&gh, &los, PaperTwoRadio(kPaperTwoSigma),
                                  options.seed * 7919 + row * 31 + static_cast<size_t>(speed * 10));
      const auto path = sim::SamplePath(sim::AislePath(gh.aisles[row], height, row % 2 == 1), speed,
                                        rate, 2000.0);
      std::vector<sim::SimReport> reports;
      std::vector<core::Measurement> stream;
      std::vector<double> times;
      std::vector<Vec3> truth;
      std::vector<Vec3> velocity;
      for (size_t k = 0; k < path.size(); ++k) {
        reports.clear();
        model.Measure(tag, path[k].pos, path[k].vel, path[k].t, static_cast<std::uint32_t>(k),
                      &reports);
        for (sim::SimReport& r : reports) {
          stream.push_back(r.m);
          times.push_back(r.t);
          truth.push_back(r.true_pos);
          velocity.push_back(r.true_vel);
        }
      }
      // Raw and the paper's heading-line projection (eq. 11-13): each raw fix projected onto the
      // line through the previous estimate along the vehicle's heading (its own compass: the true
      // heading with 1 degree of noise).
      std::mt19937_64 rng(options.seed + row);
      std::normal_distribution<double> heading_noise(0.0, M_PI / 180.0);
      // The projection starts from the mean of the first ten raw fixes.
      constexpr int kStartFixes = 10;
      int started = 0;
      Vec2 prev = Vec2::Zero();
      const Vec2 mid = 0.5 * (gh.bounds_min + gh.bounds_max);
      Vec3 last(mid.x(), mid.y(), height);
      for (size_t k = 0; k < stream.size(); ++k) {
        const auto& blink = std::get<core::TdoaBlink>(stream[k]);
        const auto obs = Arrivals(gh, blink, model.tdoa_sigma() / std::sqrt(2.0));
        // Started from the previous fix: of the two roots three anchors allow, the one nearby.
        const core::Solution s = core::SolveTdoaArrivals2D(obs.data(), static_cast<int>(obs.size()),
                                                           height, core::SolverOptions(), &last);
        if (!s.ok()) continue;
        last = s.pos;
        const Vec2 fix = s.pos.head<2>();
        err_raw.push_back((fix - truth[k].head<2>()).norm());
        if (started < kStartFixes) {
          prev = (prev * started + fix) / (started + 1);
          ++started;
          if (started < kStartFixes) continue;
        } else {
          const double th = std::atan2(velocity[k].y(), velocity[k].x()) + heading_noise(rng);
          const Vec2 u(std::cos(th), std::sin(th));
          prev = prev + u * u.dot(fix - prev);
        }
        err_proj.push_back((prev - truth[k].head<2>()).norm());
      }
      // Ours: the Engine with the tracker and the lane constraint, tuned to a slow sprayer.
      core::EngineOptions eo;
      eo.tracker.accel_sigma = 0.02;  // m/s^2: it holds its speed
      eo.lane.lateral_sigma = 0.02;   // it runs on the heating-pipe rails of its row
      eo.lane.min_speed = 0.05;       // m/s: it crawls
      core::Engine engine(gh, eo);
      core::EngineOutput out;
      for (size_t k = 0; k < stream.size(); ++k) {
        out.fixes.clear();
        (void)engine.Push(stream[k], times[k], &out);
        for (const core::Fix& f : out.fixes) {
          // The fix belongs to report k (TDOA: one report, one epoch, at once).
          err_trk.push_back((f.pos - truth[k]).head<2>().norm());
        }
      }
    }
    const std::vector<double>* errs[3] = {&err_raw, &err_proj, &err_trk};
    const char* names[3] = {"raw TDOA", "heading projection (paper)", "ours: tracker + lane"};
    for (int m = 0; m < 3; ++m) {
      const auto& e = *errs[m];
      result.table.rows.push_back({Num(speed, "%.1f"), names[m], Pct(Share(e, 0.0, 0.08)),
                                   Pct(Share(e, 0.08, 0.15)), Pct(Share(e, 0.15, 1e9)),
                                   Mm(core::ComputeErrorStats(e).rmse)});
    }
    result.speed.push_back(speed);
    result.raw_within8.push_back(Share(err_raw, 0.0, 0.08));
    result.projection_within8.push_back(Share(err_proj, 0.0, 0.08));
    result.tracker_within8.push_back(Share(err_trk, 0.0, 0.08));
  }
  result.table.note =
      "The robot drives " + std::to_string(rows) + " row(s) of the glasshouse per speed, " +
      Num(rate, "%.0f") + " Hz TDOA blinks (the radio of table 1), seed " +
      std::to_string(options.seed) + ". The paper reports on average " + Pct(kPaperRaw8) +
      " of raw fixes and " + Pct(kPaperProjection8) + " after its projection within 8 cm.";
  return result;
}

}  // namespace rtls::eval
